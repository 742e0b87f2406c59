#!/usr/bin/env bash
# Fails, naming them, when a public header of include/levgp/ is missing from the umbrella header
# levgp/levgp.h (docs/api.md promises that it includes every one; the deprecated old spellings
# are left out).
set -euo pipefail
cd "$(dirname "$0")/../include"
missing=()
while IFS= read -r header; do
  case "$header" in
    levgp/levgp.h | levgp/kernels/neighbor_search.h) continue ;;
  esac
  grep -q "^#include \"$header\"" levgp/levgp.h || missing+=("$header")
done < <(find levgp -name '*.h' | sort)
if [ ${#missing[@]} -gt 0 ]; then
  printf 'check_umbrella: levgp/levgp.h does not include %s\n' "${missing[@]}" >&2
  exit 1
fi
echo "check_umbrella: levgp/levgp.h includes every public header"
