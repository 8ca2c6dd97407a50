#!/usr/bin/env bash
# Creates (once) the virtual environment that the demo and the tests use:
# pinned ROS 2 Jazzy wheels, the package's dependencies and the package itself
# (editable). A second run finds the stamp and reuses the venv as it is.
#
#   scripts/setup_env.sh [runtime|test]      (default: runtime)
#
# The venv is .venv in the checkout unless IR_VENV names another folder.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv=${IR_VENV:-$root/.venv}
profile=${1:-runtime}
case "$profile" in
  runtime) reqs=("$root/requirements/runtime.txt") ;;
  test) reqs=("$root/requirements/runtime.txt" "$root/requirements/test.txt") ;;
  *) echo "setup_env.sh: unknown profile '$profile' (runtime|test)" >&2; exit 2 ;;
esac

# ROS 2 Jazzy wheels exist for CPython 3.11 and 3.12.
python=""
for candidate in python3 python3.12 python3.11; do
  if command -v "$candidate" >/dev/null 2>&1 \
     && "$candidate" -c 'import sys; sys.exit(sys.version_info[:2] not in ((3, 11), (3, 12)))' 2>/dev/null; then
    python=$candidate
    break
  fi
done
if [ -z "$python" ]; then
  echo "setup_env.sh: needs CPython 3.11 or 3.12 (the ROS 2 Jazzy wheels exist for those)" >&2
  exit 1
fi

stamp="$venv/.invariant_recognition-$profile"
# The compiled kernel's sources too: a changed kernel is rebuilt by the editable install below.
want=$(cat "${reqs[@]}" "$root/setup.py" "$root"/invariant_recognition/_kernels/*.cpp | sha256sum | cut -d' ' -f1)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x "$venv/bin/python" ]; then
  exit 0
fi

echo "Setting up $venv ($profile) with $($python --version)..." >&2
log=$(mktemp)
trap 'rm -f "$log"' EXIT
run() {
  if ! "$@" >>"$log" 2>&1; then
    cat "$log" >&2
    echo "setup_env.sh: failed: $*" >&2
    exit 1
  fi
}
[ -x "$venv/bin/python" ] || run "$python" -m venv "$venv"
pip=("$venv/bin/python" -m pip install --disable-pip-version-check)
run "${pip[@]}" --upgrade "pip>=24" "setuptools>=70,<80" wheel
req_args=()
for r in "${reqs[@]}"; do req_args+=(-r "$r"); done
run "${pip[@]}" "${req_args[@]}"
run "${pip[@]}" --no-deps --no-build-isolation -e "$root"
echo "$want" > "$stamp"
