# shellcheck shell=bash
# Shared body of the scripts/ tools: set up if needed, enter the environment, run a module.
#   source "$ROOT/scripts/lib/run_tool.sh" MODULE "$@"
set -euo pipefail
_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd -P)"
"$_root/scripts/setup" >&2
source "$_root/scripts/env.sh"
_module="$1"
shift
exec "$_root/.venv/bin/python" -m "$_module" "$@"
