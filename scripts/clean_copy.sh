#!/usr/bin/env bash
# Copies the files that git tracks in SOURCE, as they are in its working tree (uncommitted edits
# included), into a fresh DEST: the tree that a user clones, with no build directory and nothing
# untracked, so that a build in DEST can only use what a commit would carry.
#   scripts/clean_copy.sh SOURCE DEST      (the ctest fixture python_package_tree)
set -euo pipefail
source_dir="$(cd "$1" && pwd)"
dest="$2"
git -C "$source_dir" rev-parse --is-inside-work-tree > /dev/null ||
  { echo "clean_copy.sh: $source_dir is not a git working tree"; exit 1; }
rm -rf "$dest"
mkdir -p "$dest"
cd "$source_dir"
# A tracked file deleted in the working tree is left out, as the next commit would leave it.
git ls-files -z | while IFS= read -r -d '' file; do
  [ -e "$file" ] && printf '%s\0' "$file"
done | tar --null -T - -cf - | tar -xf - -C "$dest"
echo "clean_copy.sh: $(find "$dest" -type f | wc -l) files in $dest"
