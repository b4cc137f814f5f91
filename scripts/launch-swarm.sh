#!/usr/bin/env bash
# Launch a learning swarm: one world-server process and one agent process per module,
# talking over iceoryx2 shared memory, run by the coordinator.
#
#   scripts/launch-swarm.sh --modules 6                 # 6 agent processes, sensible defaults
#   scripts/launch-swarm.sh --modules 20 --episodes 2000 --seed 3 --out runs/swarm20
#   scripts/launch-swarm.sh --algorithm igaps --modules 10   # agents join stage by stage
#
# Takes every option of `coordinator train` (see `coordinator swarm --help`); builds the
# binaries (release) if they are missing or stale, and returns the run's exit status.
# Watch the robot live from another terminal: target/release/coordinator watch runs/swarm
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

case "${1:-}" in
    -h|--help)
        sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'
        exit 0
        ;;
esac

if ! command -v cargo >/dev/null 2>&1 && [ -f "$HOME/.cargo/env" ]; then
    # shellcheck disable=SC1091
    . "$HOME/.cargo/env"
fi
# Incremental: a no-op when the binaries are up to date.
cargo build --release --quiet --bin coordinator --bin world-server --bin agent

has_out=0
has_modules=0
for a in "$@"; do
    case "$a" in
        --out|--out=*) has_out=1 ;;
        --modules|--modules=*|--lattice|--lattice=*|--config|--config=*) has_modules=1 ;;
    esac
done
args=("$@")
[ "$has_modules" = 1 ] || args+=(--modules 6)
[ "$has_out" = 1 ] || args+=(--out runs/swarm)

exec "$root/target/release/coordinator" swarm "${args[@]}"
