# Sourced by ./run and ./test: find Python >= 3.12, create .venv and install the project when
# missing or when pyproject.toml changed. Prints what to install when no suitable Python exists.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$repo/.venv"
stamp="$venv/.mca-fem-installed"

find_python() {
    local cand
    for cand in "${MCA_FEM_PYTHON:-}" python3 python3.13 python3.12 python; do
        [ -n "$cand" ] || continue
        command -v "$cand" >/dev/null 2>&1 || continue
        if (cd "$repo" && "$cand" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)') 2>/dev/null; then
            (cd "$repo" && command -v "$cand"); return 0
        fi
    done
    return 1
}

# This machine's pip configuration may list index locations (file:// folders) that hold no
# page for a package; pip then warns once per package ("WARNING: Location 'file:///...' is
# ignored: it is neither a file nor a directory."), some 35 lines per install. Those lines
# are dropped from pip's stderr; every other line, and pip's exit code, are kept.
pip_quiet() {
    local ignored="^WARNING: Location '[^']*' is ignored: it is neither a file nor a directory\.?$"
    { "$venv/bin/python" -m pip "$@" 2>&1 1>&3 3>&- | { grep -v -E "$ignored" || true; } >&2; } 3>&1
}

want="$(sha1sum "$repo/pyproject.toml" | cut -d' ' -f1)"
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    if [ ! -x "$venv/bin/python" ]; then
        if ! py="$(find_python)"; then
            echo "mca-fem needs Python >= 3.12 (none found as python3, python3.13 or python3.12)." >&2
            echo "Install one, e.g. 'apt-get install python3.12 python3.12-venv' or 'pyenv install 3.12'," >&2
            echo "or point MCA_FEM_PYTHON at an interpreter, then run this command again." >&2
            exit 1
        fi
        echo "[setup] creating $venv with $py ($("$py" --version 2>&1))"
        (cd "$repo" && "$py" -m venv "$venv")
    fi
    t0=$(date +%s)
    echo "[setup] installing mca-fem and its dependencies (dolfinx, PETSc, numba, gmsh ...)"
    pip_quiet install -q --upgrade pip
    pip_quiet install -q -e "$repo[test]"
    echo "$want" > "$stamp"
    echo "[setup] environment ready in $(( $(date +%s) - t0 )) s"
fi
export PATH="$venv/bin:$PATH"
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$repo/.numba-cache}"
