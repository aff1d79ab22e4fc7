#!/usr/bin/env bash
# Installs the Debian packages the project needs: Chromium for the browser tests and the speech
# engines the corpus is generated with. MBROLA voices live in contrib/non-free, which the default
# sources list lacks: we add an entry derived from the machine's own main entry.
set -euo pipefail
SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
PKGS=(chromium espeak-ng libespeak-ng1 flite festival festvox-kallpc16k festvox-kdlpc16k festvox-rablpc16k festvox-us-slt-hts sox libsndfile1 ffmpeg mbrola mbrola-us1 mbrola-us2 mbrola-us3 mbrola-en1 mbrola-fr1 mbrola-de2 mbrola-es1 mbrola-it3 mbrola-nl2 mbrola-pl1 mbrola-br1 ktuberling-data)
missing=()
for p in "${PKGS[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -eq 0 ]; then echo "system packages: all present"; exit 0; fi
src=/etc/apt/sources.list.d/debian.sources
extra=/etc/apt/sources.list.d/facepolicy-contrib.sources
if [ -f "$src" ] && [ ! -f "$extra" ]; then
  # Same mirrors and suites as the main entry, other components.
  sed -E 's/^Components:.*/Components: contrib non-free/' "$src" | $SUDO tee "$extra" >/dev/null
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
