#!/usr/bin/env bash
# A checkout of another revision that Python imports whole, for side-by-side benchmarks:
#   scripts/revision_tree.sh REV DIR
#   cd DIR && PYTHONPATH=DIR NUMBA_CACHE_DIR=DIR/.numba-cache /path/to/main/.venv/bin/python ...
# (not from the main checkout's folder: `python -m`/`-c` put the working folder first on
# sys.path, and the main checkout's mca_fem would win over PYTHONPATH)
# `coupling/` and `meshes/` sit at the top of the repository and the editable install maps
# `mca_fem.coupling` and `mca_fem.meshes` onto this checkout's folders. A plain worktree on
# PYTHONPATH therefore imports its own `mca_fem` but *this* checkout's coupling and meshes, so
# a comparison of coupling or mesh code against it compares the new code with itself. The
# links below make the revision's own folders the sub-packages; the script checks it.
set -euo pipefail
if [ $# -ne 2 ]; then
  echo "usage: scripts/revision_tree.sh REV DIR (a git revision and a new directory)" >&2
  exit 2
fi
rev=$1
dir=$2
here=$(cd "$(dirname "$0")/.." && pwd)
git -C "$here" worktree add --detach -q "$dir" "$rev"
ln -s ../coupling "$dir/mca_fem/coupling"
ln -s ../meshes "$dir/mca_fem/meshes"
(cd "$dir" && PYTHONPATH="$dir" "$here/.venv/bin/python" - "$dir") <<'PY'
import os, sys
import mca_fem.coupling, mca_fem.meshes
root = os.path.realpath(sys.argv[1])
for m in (mca_fem, mca_fem.coupling, mca_fem.meshes):
    path = os.path.realpath(m.__file__)
    if not path.startswith(root + os.sep):
        sys.exit(f"revision_tree: {m.__name__} imports from {path}, not from {root}")
print(f"revision_tree: {root} imports mca_fem, mca_fem.coupling and mca_fem.meshes from itself")
PY
echo "remove with: git worktree remove --force $dir"
