"""A corpus of real recorded speech from Debian packages (`facepolicy realspeech`): fetched,
converted to the corpus's 16 kHz audio, aligned to its phones and animated by the corpus's rules,
in the synthetic corpus's layout. `phones.transcript_phones` gives any language's phones."""
