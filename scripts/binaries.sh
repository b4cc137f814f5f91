# Sourced by the scripts: builds the release binaries (incremental: a no-op when up to
# date) and sets `bins` to the directory they are in. No cd: cargo finds the workspace by
# --manifest-path, so the caller's relative paths keep meaning what they meant; the
# target directory is cargo's own (CARGO_TARGET_DIR, a .cargo/config.toml, or target/).
srmr_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if ! command -v cargo >/dev/null 2>&1 && [ -f "$HOME/.cargo/env" ]; then
    # shellcheck disable=SC1091
    . "$HOME/.cargo/env"
fi
# The three binaries a swarm runs (coordinator, world-server, agent), out of the
# workspace's default members: their dependencies' features are those of the README's
# build (`cargo build --release`; checked: after that build, this one finds all 156 of its
# units fresh), so neither rebuilds what the other built, and the main command skips the
# test tools (fault-agent and its library: 34 s of a 3 min 57 s fresh build on 2 cores,
# issue 22). Zenoh only when the caller's options ask for it (`--transport zenoh`) or
# SRMR_ZENOH=1: the build with the `zenoh` feature (README, "Modules on several
# machines"), of the default members or, with SRMR_ALL_TARGETS=1, of every target.
srmr_features=()
if [ "${SRMR_ZENOH:-0}" = 1 ]; then
    srmr_features=(--features zenoh)
else
    srmr_prev=""
    for a in "$@"; do
        if [ "$a" = --transport=zenoh ] || { [ "$srmr_prev" = --transport ] && [ "$a" = zenoh ]; }; then
            srmr_features=(--features zenoh)
        fi
        srmr_prev=$a
    done
fi
# SRMR_ALL_TARGETS=1: build as .ci/run does (every package, every target), so that a
# target directory built that way is found up to date instead of rebuilt with other
# features (the integration tests' launch-script test, under .ci/run).
if [ "${SRMR_ALL_TARGETS:-0}" = 1 ]; then
    srmr_features+=(--workspace --all-targets)
elif [ ${#srmr_features[@]} = 0 ]; then
    srmr_features=(--bin coordinator --bin world-server --bin agent)
    # The tests' faulty peer, for a swarm that asks for one (`--agent-misbehave`).
    for a in "$@"; do
        case "$a" in --agent-misbehave|--agent-misbehave=*) srmr_features+=(--bin fault-agent) ;; esac
    done
fi
# The variables cargo sets for a package's build or test process (CARGO_MANIFEST_DIR,
# CARGO_PKG_NAME, ...) must not reach this build: some build scripts (ring's, under Zenoh)
# watch them, so a build from inside a cargo test or `cargo run` would see them "changed",
# rebuild half of Zenoh and relink every binary under the processes still using them.
srmr_cargo_vars=$(env | sed -n 's/^\(CARGO_PKG_[A-Z_]*\|CARGO_MANIFEST_[A-Z_]*\|CARGO_CRATE_NAME\|CARGO_BIN_NAME\|CARGO_PRIMARY_PACKAGE\|CARGO_TARGET_TMPDIR\)=.*/\1/p')
# shellcheck disable=SC2086
[ -z "$srmr_cargo_vars" ] || unset $srmr_cargo_vars
cargo build --release --quiet --manifest-path "$srmr_root/Cargo.toml" "${srmr_features[@]}"
bins="$(cargo metadata --format-version 1 --no-deps --manifest-path "$srmr_root/Cargo.toml" |
    sed -n 's/.*"target_directory":"\([^"]*\)".*/\1/p')/release"
if [ ! -x "$bins/coordinator" ]; then
    echo "$(basename "$0"): cannot find the built coordinator in '$bins'" >&2
    exit 1
fi
