"""The quality report: the paper's comparisons and ablations on the corpus's test split
(`facepolicy report`, reports/quality.md)."""
