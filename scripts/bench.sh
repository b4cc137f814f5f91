#!/usr/bin/env bash
# The benchmarks of issues 7 and 14 (see BENCHMARKS.md): engine vs floor loop, swarm vs
# two-process ping-pong on one core and spread over the cores, idle agent CPU, RSS at 70
# agents, growth of a round's cost.
#
#   scripts/bench.sh                 # everything, a few minutes on 2 cores
#   QUICK=1 scripts/bench.sh         # shorter runs (rougher figures)
#   DIVAN=1 scripts/bench.sh         # also divan's statistics for the engine episodes
#   ONLY=placement scripts/bench.sh  # only the ping-pong and the swarm by placement
#   scripts/bench.sh checkpoints     # only the checkpoints' cost over the run's length
#   scripts/bench.sh transport       # only the swarm over iceoryx2 against Zenoh
#   scripts/bench.sh against DIR     # this build's swarm against another build's (DIR: its target/release)
#   scripts/bench.sh rounds          # only the two settings of a synchronous round (--rounds)
#   scripts/bench.sh scale           # only the swarm at 6, 70, 300 and 1,000 agents and the engine at 10^4-10^6
#   scripts/bench.sh stop            # only scale's stop and busy parts (1,000 agents stopped; 300 beside busy loops)
#
# Builds with CARGO_TARGET_DIR (default: target), the workspace's binaries with the `zenoh`
# feature as .ci/run does (a test run afterwards finds the binaries it expects). Writes its
# raw outputs to ${BENCH_OUT:-runs/bench}/.
set -euo pipefail
cd "$(dirname "$0")/.."
TARGET=${CARGO_TARGET_DIR:-target}
export CARGO_TARGET_DIR=$TARGET
OUT=${BENCH_OUT:-runs/bench}
mkdir -p "$OUT"
B=$TARGET/release
QUICK=${QUICK:-0}

# Checkpoints whose cost does not grow with the run (issue 13): `coordinator train
# --modules 6 --seed 1` at 10,000, 100,000 and 1,000,000 episodes with the default
# checkpointing (every 100 episodes), each run in turn with the same run with none but the
# last (--checkpoint-every 0), repeated (5, 3 and 2 times; the machine is shared, so a run
# alone means little); episodes/s from the run's own clock (timings.csv: the episodes, not
# the process start); medians; the 10,000-episode rate over each size's (1.00: no growth).
median() { sort -g | awk '{v[NR]=$1} END{if (NR%2) print v[(NR+1)/2]; else print (v[NR/2]+v[NR/2+1])/2}'; }
bench_checkpoints() {
    echo
    echo "== checkpoints: episodes/s over the run's length (train --modules 6 --seed 1; medians)"
    local sizes=(10000 100000 1000000) reps=(5 3 2)
    [ "$QUICK" = 1 ] && sizes=(10000 100000 300000) && reps=(3 2 1)
    printf '%9s %12s %5s %14s %14s %12s %11s\n' episodes checkpoints runs "default ep/s" "every-0 ep/s" "default/0" "vs 10,000"
    local base="" n k r every d secs rates
    for k in "${!sizes[@]}"; do
        n=${sizes[$k]}
        declare -A rates=([100]="" [0]="")
        for r in $(seq 1 "${reps[$k]}"); do
            for every in 100 0; do
                d=$OUT/checkpoints-$n-every-$every
                rm -rf "$d"
                "$B/coordinator" train --modules 6 --seed 1 --episodes "$n" --checkpoint-every "$every" --out "$d" >"$d.log" 2>&1
                secs=$(awk -F, '$1=="total"{print $2}' "$d/timings.csv")
                rates[$every]+="$(awk -v n="$n" -v s="$secs" 'BEGIN{printf "%.0f", n/s}') "
            done
            cmp -s "$OUT/checkpoints-$n-every-100/curve.csv" "$OUT/checkpoints-$n-every-0/curve.csv" ||
                echo "  !! the curves of $n episodes differ"
        done
        echo "  $n episodes, every run's episodes/s: default ${rates[100]}; every-0 ${rates[0]}" >>"$OUT/checkpoints.txt"
        local m100 m0
        m100=$(echo "${rates[100]}" | tr ' ' '\n' | grep . | median)
        m0=$(echo "${rates[0]}" | tr ' ' '\n' | grep . | median)
        [ -z "$base" ] && base=$m100
        printf '%9s %12s %5s %14.0f %14.0f %12.2f %11.2f\n' "$n" $((n / 100)) "${reps[$k]}" "$m100" "$m0" \
            "$(awk -v a="$m100" -v b="$m0" 'BEGIN{print b/a}')" "$(awk -v r="$m100" -v b="$base" 'BEGIN{print b/r}')"
        rm -f "$OUT/checkpoints-$n-every-0/curve.csv" "$OUT/checkpoints-$n-every-100/curve.csv"
    done
    echo "  (default/0: every-0's rate over the default's, what checkpointing costs; checkpoint.bin $(stat -c %s "$OUT/checkpoints-${sizes[0]}-every-100/checkpoint.bin") bytes at every size; every run: $OUT/checkpoints.txt)"
}

# Zenoh against iceoryx2 (issue 16): the same synchronous swarm (pooled GAPS, T = 50,
# --seed 1) over each transport, run in turn, repeated; episodes/s from the run's own clock
# (timings.csv) and the time per turn (an episode's wall time / (agents x 50)); medians.
# iceoryx2 on one core (its default) and spread; Zenoh as it runs (it takes no --placement:
# TCP over loopback, the kernel places its threads). Every curve must equal the first's.
bench_transport() {
    echo
    echo "== transports: the same swarm over iceoryx2 and Zenoh (synchronous pooled GAPS, T = 50; medians)"
    local reps=3 n t r d per
    [ "$QUICK" = 1 ] && reps=1
    declare -A EP=([6]=200 [20]=40)
    [ "$QUICK" = 1 ] && EP=([6]=60 [20]=12)
    printf '%7s %22s %9s %5s %11s %9s %12s %6s\n' agents transport episodes runs episodes/s us/turn "vs iceoryx2" load
    for n in 6 20; do
        declare -A MED=()
        for t in "iceoryx2 one-core" "iceoryx2 spread" "zenoh"; do
            local rates="" l
            l=$(load)
            for r in $(seq 1 "$reps"); do
                d=$OUT/transport$n-${t// /-}
                rm -rf "$d"
                case $t in
                "iceoryx2 one-core") set -- --transport iceoryx2 --placement one-core ;;
                "iceoryx2 spread") set -- --transport iceoryx2 --placement spread ;;
                zenoh) set -- --transport zenoh ;;
                esac
                "$B/coordinator" swarm --modules "$n" --episodes "${EP[$n]}" --seed 1 "$@" --out "$d" >"$d.log" 2>&1
                per=$(awk -F, '$1=="per_episode"{print $2}' "$d/timings.csv")
                rates+="$(awk -v p="$per" 'BEGIN{print 1/p}') "
                cmp -s "$d/curve.csv" "$OUT/transport$n-iceoryx2-one-core/curve.csv" ||
                    echo "  !! $d/curve.csv differs from the iceoryx2 run's"
            done
            MED[$t]=$(echo "$rates" | tr ' ' '\n' | grep . | median)
            awk -v n="$n" -v t="$t" -v e="${EP[$n]}" -v k="$reps" -v m="${MED[$t]}" -v b="${MED[iceoryx2 one-core]}" -v l="$l" 'BEGIN{
                printf "%7d %22s %9d %5d %11.1f %9.1f %12.2f %6s\n", n, t, e, k, m, 1e6/(m*n*50), m/b, l }'
        done
    done
    echo "  vs iceoryx2: episodes/s over iceoryx2 on one core's. Both carry the same protocol's messages"
    echo "  (per look a Look and a Plan; per episode the control messages); Zenoh adds its own (the first"
    echo "  send's match, credit queries when an inbox fills), not counted here."
}

# This build's swarm against another build's (issue 14: what a change to the transport or
# the loops buys): `scripts/bench.sh against DIR`, DIR holding the other build's
# coordinator, world-server and agent (e.g. a worktree of another commit, built with
# `cargo build --workspace --release --features zenoh`, its target/release). The same synchronous swarm
# (pooled GAPS, T = 50, --seed 1, one core) with each build in turn, pair by pair (the
# ratio of a pair is taken while the machine's speed is the same), at 6, 20 and 70 agents
# (or the sizes in SIZES, e.g. SIZES="70 300 1000": from 300 on at the default placement,
# as bench_scale runs them); episodes/s from the run's own clock (timings.csv), and each
# run's wall time from its launch to its exit (start-up, episodes and stop); the two
# curves must be equal.
bench_against() {
    local other=$1 pairs=5 n p d e this that t0
    [ "$QUICK" = 1 ] && pairs=2
    [ -x "$other/coordinator" ] || { echo "bench.sh against: no coordinator in $other" >&2; exit 2; }
    declare -A EP=([6]=600 [20]=150 [70]=30 [300]=10 [1000]=10)
    [ "$QUICK" = 1 ] && EP=([6]=200 [20]=40 [70]=10 [300]=4 [1000]=4)
    echo
    echo "== this build ($B) against $other: the same swarm (one core below 300 agents), in turn (episodes/s; medians of $pairs pairs)"
    printf '%7s %9s %12s %12s %12s %10s %10s %11s %6s\n' agents episodes "this ep/s" "other ep/s" "this/other" \
        "this s" "other s" "this/other" load
    for n in ${SIZES:-6 20 70}; do
        local ratios="" mine="" theirs="" walls="" l place=one-core
        local -A W=()
        [ "$n" -ge 300 ] && place=default
        [ -n "${EP[$n]:-}" ] || EP[$n]=10
        l=$(load)
        for p in $(seq 1 "$pairs"); do
            for e in "$B" "$other"; do
                d=$OUT/against$n-$([ "$e" = "$B" ] && echo this || echo other)
                rm -rf "$d"
                t0=$(date +%s%N)
                if [ "$place" = one-core ]; then
                    "$e/coordinator" swarm --modules "$n" --episodes "${EP[$n]}" --seed 1 --placement one-core --out "$d" >"$d.log" 2>&1
                else
                    "$e/coordinator" swarm --modules "$n" --episodes "${EP[$n]}" --seed 1 --out "$d" >"$d.log" 2>&1
                fi
                W[$e]=$(awk -v t="$(( $(date +%s%N) - t0 ))" 'BEGIN{printf "%.2f", t/1e9}')
            done
            cmp -s "$OUT/against$n-this/curve.csv" "$OUT/against$n-other/curve.csv" ||
                echo "  !! the two builds' curves differ at $n agents"
            this=$(awk -F, '$1=="per_episode"{print 1/$2}' "$OUT/against$n-this/timings.csv")
            that=$(awk -F, '$1=="per_episode"{print 1/$2}' "$OUT/against$n-other/timings.csv")
            mine+="$this "
            theirs+="$that "
            ratios+="$(awk -v a="$this" -v b="$that" 'BEGIN{print a/b}') "
            walls+="${W[$B]}/${W[$other]} "
        done
        echo "  $n agents, each pair's this/other: $ratios; wall s (this/other): $walls" >>"$OUT/against.txt"
        printf '%7d %9d %12.1f %12.1f %12.2f %10.2f %10.2f %11.2f %6s\n' "$n" "${EP[$n]}" \
            "$(echo "$mine" | tr ' ' '\n' | grep . | median)" "$(echo "$theirs" | tr ' ' '\n' | grep . | median)" \
            "$(echo "$ratios" | tr ' ' '\n' | grep . | median)" \
            "$(echo "$walls" | tr ' ' '\n' | grep . | cut -d/ -f1 | median)" \
            "$(echo "$walls" | tr ' ' '\n' | grep . | cut -d/ -f2 | median)" \
            "$(echo "$walls" | tr ' ' '\n' | grep . | awk -F/ '{print $1/$2}' | median)" "$l"
    done
    echo "  (ep/s: the run's own clock, episodes only; s: each run's wall time, launch to exit)"
    echo "  (every pair's ratio: $OUT/against.txt)"
}

# The two settings of a synchronous round (issue 14: fewer wake-ups per round; batched
# rounds went in issue 22): the same synchronous swarm (pooled GAPS, T = 50, --seed 1)
# with `--rounds turns` and `plans` in turn, pair by pair, at 6, 20 and 70 agents, on one
# core and spread; episodes/s from the run's own clock (timings.csv); the curves must be equal;
# the world's frames for the turns per turn (messages.csv's turn_frames over the turns).
bench_rounds() {
    local reps=3 n place p d r l
    [ "$QUICK" = 1 ] && reps=1
    declare -A EP=([6]=600 [20]=150 [70]=30)
    [ "$QUICK" = 1 ] && EP=([6]=200 [20]=40 [70]=10)
    echo
    echo "== synchronous rounds: turns and plans (episodes/s; medians of $reps runs of each, in turn)"
    printf '%9s %7s %9s %8s %11s %10s %14s %6s\n' placement agents episodes rounds episodes/s "vs turns" "frames/turn" load
    for place in one-core spread; do
        for n in 6 20 70; do
            declare -A RATE=() RATIO=()
            l=$(load)
            for p in $(seq 1 "$reps"); do
                for r in turns plans; do
                    d=$OUT/rounds$n-$place-$r
                    rm -rf "$d"
                    "$B/coordinator" swarm --modules "$n" --episodes "${EP[$n]}" --seed 1 --placement "$place" --rounds "$r" --out "$d" >"$d.log" 2>&1
                    RATE[$r]+="$(awk -F, '$1=="per_episode"{print 1/$2}' "$d/timings.csv") "
                done
                for r in plans; do
                    cmp -s "$OUT/rounds$n-$place-turns/curve.csv" "$OUT/rounds$n-$place-$r/curve.csv" ||
                        echo "  !! the curves of turns and $r differ at $n agents ($place)"
                    RATIO[$r]+="$(awk -F, '$1=="per_episode"{print 1/$2}' "$OUT/rounds$n-$place-$r/timings.csv" |
                        awk -v t="$(awk -F, '$1=="per_episode"{print 1/$2}' "$OUT/rounds$n-$place-turns/timings.csv")" '{print $1/t}') "
                done
            done
            for r in turns plans; do
                local per ratio=1
                per=$(awk -F, -v n="$n" -v e="${EP[$n]}" 'NR>1{f+=$6} END{printf "%.3f", f/(n*e*50)}' "$OUT/rounds$n-$place-$r/messages.csv")
                [ "$r" != turns ] && ratio=$(echo "${RATIO[$r]}" | tr ' ' '\n' | grep . | median)
                echo "  $n agents $place $r: episodes/s ${RATE[$r]}; over turns' ${RATIO[$r]:-}" >>"$OUT/rounds.txt"
                printf '%9s %7d %9d %8s %11.1f %10.2f %14s %6s\n' "$place" "$n" "${EP[$n]}" "$r" \
                    "$(echo "${RATE[$r]}" | tr ' ' '\n' | grep . | median)" "$ratio" "$per" "$l"
            done
            unset RATE RATIO
        done
    done
    echo "  vs turns: the median of each pair's ratio to the turns run beside it; frames/turn: the"
    echo "  world's looks per turn (one a turn in turns);"
    echo "  every run: $OUT/rounds.txt"
}

# A thousand agent processes (issue 23): the same synchronous swarm (pooled GAPS, T = 50,
# --seed 1, default placement) at 6, 70, 300, 700 and 1,000 agents (a machine whose
# RLIMIT_NOFILE is below about 28,000 refuses 1,000 at once, coordinator/src/swarm/limits.rs): start-up (every agent's
# endpoint open; the first episode's row written), episodes/s and the cost per agent per
# episode from timings.csv, the CPU of all agents while idle (the coordinator stopped
# with SIGSTOP for 5 s after the first episode), RSS and PSS per agent (smaps_rollup, the
# mean of up to 20 agents), and the curve against the engine's; the load beside each. Then
# the engine alone at 10^4, 10^5 and 10^6 modules (one episode of 5 rounds each).
scale_ticks() { awk '{print $14+$15}' /proc/"$1"/stat 2>/dev/null || echo 0; }
bench_scale() {
    local n e d c t0 l up first pids before after per rss pss k p split
    declare -A EP=([6]=200 [70]=30 [300]=10 [1000]=10)
    [ "$QUICK" = 1 ] && EP=([6]=50 [70]=10 [300]=4 [1000]=4)
    echo
    echo "== scale: the synchronous swarm from 6 to 1,000 agents (pooled GAPS, T = 50, --seed 1, default placement)"
    printf '%6s %8s %9s %9s %10s %13s %11s %11s %11s %9s %9s %7s %6s\n' agents episodes "up (s)" "1st ep (s)" episodes/s "ms/agent/ep" "play ms/ag" "learn ms/ag" "idle CPU %" "RSS kB" "PSS kB" curve load
    for n in 6 70 300 1000; do
        e=${EP[$n]}
        d=$OUT/scale$n
        rm -rf "$d" "$d-engine"
        l=$(load)
        "$B/coordinator" train --modules "$n" --episodes "$e" --seed 1 --out "$d-engine" >"$d-engine.log" 2>&1
        # The timed run (nothing paused), then the idle run (the coordinator stopped).
        # (with each episode's split into the world playing it and the agents learning
        # from it: the coordinator's debug event "episode timed")
        if ! RUST_LOG=warn,coordinator::swarm::episode=debug "$B/coordinator" swarm --modules "$n" --episodes "$e" --seed 1 --out "$d" >"$d.log" 2>&1; then
            echo "  $n agents: $(grep -v '^\s*$' "$d.log" | tail -1)"
            continue
        fi
        per=$(awk -F, '$1=="per_episode"{print $2}' "$d/timings.csv" 2>/dev/null)
        split=$(awk -v n="$n" '/episode timed/ {
                gsub(/\033\[[0-9;]*m/, "")
                for (i = 1; i <= NF; i++) {
                    if ($i ~ /^play_ms=/) { sub(/^play_ms=/, "", $i); p += $i }
                    if ($i ~ /^learn_ms=/) { sub(/^learn_ms=/, "", $i); l += $i }
                }
                k++ }
            END { if (k) printf "%.3f %.3f", p / k / n, l / k / n; else printf "- -" }' "$d.log")
        rm -rf "$d-idle"
        t0=$(date +%s%N)
        "$B/coordinator" swarm --modules "$n" --episodes 100000 --seed 1 --out "$d-idle" >"$d-idle.log" 2>&1 &
        c=$!
        up=- first=-
        while kill -0 "$c" 2>/dev/null; do
            if [ "$up" = - ] && [ "$(pgrep -P "$c" -x agent | wc -l)" -ge "$n" ]; then
                up=$(awk -v t="$(( $(date +%s%N) - t0 ))" 'BEGIN{printf "%.1f", t/1e9}')
            fi
            if [ -f "$d-idle/curve.csv" ] && [ "$(wc -l <"$d-idle/curve.csv")" -ge 2 ]; then
                first=$(awk -v t="$(( $(date +%s%N) - t0 ))" 'BEGIN{printf "%.1f", t/1e9}')
                break
            fi
            sleep 0.1
        done
        if [ "$first" = - ]; then
            wait "$c"
            echo "  $n agents: no episode: $(grep -v '^\s*$' "$d-idle.log" | tail -1)"
            continue
        fi
        pids=$(pgrep -P "$c" -x agent)
        kill -STOP "$c"
        sleep 1
        before=0; for p in $pids; do before=$((before + $(scale_ticks "$p"))); done
        sleep 5
        after=0; for p in $pids; do after=$((after + $(scale_ticks "$p"))); done
        rss=0; pss=0; k=0
        for p in $(echo "$pids" | head -20); do
            rss=$((rss + $(awk '/^Rss:/{print $2}' /proc/"$p"/smaps_rollup 2>/dev/null || echo 0)))
            pss=$((pss + $(awk '/^Pss:/{print $2}' /proc/"$p"/smaps_rollup 2>/dev/null || echo 0)))
            k=$((k + 1))
        done
        kill -CONT "$c"
        kill -TERM "$c"
        wait "$c" 2>/dev/null || true
        local same=differs
        cmp -s "$d/curve.csv" "$d-engine/curve.csv" && same="= engine"
        awk -v n="$n" -v e="$e" -v up="$up" -v f="$first" -v per="${per:-0}" -v ticks=$((after - before)) -v sp="$split" \
            -v rss=$((rss / (k > 0 ? k : 1))) -v pss=$((pss / (k > 0 ? k : 1))) -v same="$same" -v l="$l" 'BEGIN{
            split(sp, s, " ");
            printf "%6d %8d %9s %9s %10.2f %13.3f %11s %11s %11.2f %9d %9d %7s %6s\n", n, e, up, f, (per > 0 ? 1/per : 0),
                per*1e3/n, s[1], s[2], ticks/5, rss, pss, same, l }'
        echo "  $n agents: load $l at start, $(load) at the end; $(grep -c 'failed (' "$d.log") agents failed" >>"$OUT/scale.txt"
    done
    echo "  up: every agent process started; 1st ep: the first episode's row written (both from the launch);"
    echo "  idle CPU: all agents together over 5 s with the coordinator stopped (% of one core);"
    echo "  ms/agent/ep: timings.csv's per_episode over the agents; play / learn ms/ag: the mean episode's"
    echo "  time from RunEpisode to the world's EpisodeDone, and from there to the last agent's Updated, over the agents"
    echo
    echo "== scale: the engine alone (coordinator train, 1 episode of 5 rounds)"
    printf '%9s %10s %14s %6s\n' modules "wall (s)" "max RSS (MB)" load
    for n in 10000 100000 1000000; do
        d=$OUT/scale-engine$n
        rm -rf "$d"
        l=$(load)
        t0=$(date +%s%N)
        if /usr/bin/time -f %M -o "$d.rss" timeout 600 "$B/coordinator" train --modules "$n" --episodes 1 --steps 5 --seed 1 --checkpoint-every 0 --out "$d" >"$d.log" 2>&1; then
            awk -v t="$(( $(date +%s%N) - t0 ))" -v m="$(tail -1 "$d.rss")" -v n="$n" -v l="$l" 'BEGIN{printf "%9d %10.1f %14.0f %6s\n", n, t/1e9, m/1024, l}'
        else
            echo "  $n modules: failed or over 600 s: $(tail -1 "$d.log")"
        fi
    done
}

# Stopping at 1,000 agents (issue 23): a swarm asked to stop (SIGTERM or SIGINT to the
# coordinator, during start-up or after its second episode) or whose coordinator is
# SIGKILLed; the time from the signal until no process and no shared-memory file of the
# run is left.
bench_stop() {
    local n=1000 sig when d c rid t0 procs files
    echo
    echo "== scale: stopping $n agents (signal to the coordinator; until no process and no /dev/shm file of the run)"
    for sig_when in "TERM start" "TERM episode" "INT episode" "KILL episode"; do
        read -r sig when <<<"$sig_when"
        d=$OUT/stop-$sig-$when
        rm -rf "$d"
        "$B/coordinator" swarm --modules "$n" --episodes 100000 --seed 1 --out "$d" >"$d.log" 2>&1 &
        c=$!
        if [ "$when" = start ]; then
            while kill -0 "$c" 2>/dev/null && [ "$(pgrep -P "$c" -x agent | wc -l)" -lt $((n / 2)) ]; do sleep 0.05; done
        else
            while kill -0 "$c" 2>/dev/null && ! { [ -f "$d/curve.csv" ] && [ "$(wc -l <"$d/curve.csv")" -ge 3 ]; }; do sleep 0.05; done
        fi
        rid=$(cat "$d/run-id" 2>/dev/null || true)
        t0=$(date +%s%N)
        kill -"$sig" "$c" 2>/dev/null
        while :; do
            # (`|| true`: pgrep finds nothing at the end, and the script runs with pipefail)
            procs=$(pgrep -f -- "${rid:-no-run-id}" | wc -l || true)
            files=$(find /dev/shm -maxdepth 1 -name "rl-${rid:0:16}*" 2>/dev/null | wc -l || true)
            if [ "$procs" = 0 ] && [ "$files" = 0 ] && ! kill -0 "$c" 2>/dev/null; then break; fi
            sleep 0.05
        done
        wait "$c" 2>/dev/null || true # (a stopped run exits non-zero)
        awk -v t="$(( $(date +%s%N) - t0 ))" -v s="$sig" -v w="$when" -v l="$(load)" \
            'BEGIN{printf "  SIG%-4s during %-8s gone in %5.2f s   load %s\n", s, (w == "start" ? "start-up" : "episodes"), t/1e9, l}'
    done
}

# 300 agents beside two busy loops (issue 23): completes, no agent failed, curve = engine.
bench_busy() {
    local d=$OUT/busy300 l y1 y2 rc same=differs
    echo
    echo "== scale: 300 agents, 10 episodes, beside two busy loops"
    rm -rf "$d" "$d-engine"
    yes >/dev/null & y1=$!
    yes >/dev/null & y2=$!
    sleep 1
    l=$(load)
    rc=0
    "$B/coordinator" swarm --modules 300 --episodes 10 --seed 1 --out "$d" >"$d.log" 2>&1 || rc=$?
    kill "$y1" "$y2"
    "$B/coordinator" train --modules 300 --episodes 10 --seed 1 --out "$d-engine" >/dev/null 2>&1
    cmp -s "$d/curve.csv" "$d-engine/curve.csv" && same="= engine"
    echo "  exit $rc, $(grep -c 'failed (' "$d.log") agents failed, curve $same, load $l at start"
}

if [ "${1:-}" = scale ] || [ "${1:-}" = stop ]; then
    echo "load average at start: $(cut -d" " -f1-3 /proc/loadavg)"
    cargo build --release --workspace --bins --features zenoh -q
    load() { cut -d" " -f1 /proc/loadavg; }
    [ "$1" = stop ] || bench_scale
    bench_stop
    bench_busy
    exit 0
fi

if [ "${1:-}" = rounds ]; then
    echo "load average at start: $(cut -d" " -f1-3 /proc/loadavg)"
    cargo build --release --workspace --bins --features zenoh -q
    load() { cut -d" " -f1 /proc/loadavg; }
    bench_rounds
    exit 0
fi

if [ "${1:-}" = against ]; then
    [ -n "${2:-}" ] || { echo "usage: scripts/bench.sh against DIR (another build's target/release)" >&2; exit 2; }
    echo "load average at start: $(cut -d" " -f1-3 /proc/loadavg)"
    cargo build --release --workspace --bins --features zenoh -q
    load() { cut -d" " -f1 /proc/loadavg; }
    bench_against "$2"
    exit 0
fi

if [ "${1:-}" = transport ]; then
    echo "load average at start: $(cut -d" " -f1-3 /proc/loadavg)"
    cargo build --release --workspace --bins --features zenoh -q
    load() { cut -d" " -f1 /proc/loadavg; }
    bench_transport
    exit 0
fi

if [ "${1:-}" = checkpoints ]; then
    echo "load average at start: $(cut -d" " -f1-3 /proc/loadavg)"
    cargo build --release --workspace --bins --features zenoh -q
    bench_checkpoints
    exit 0
fi

echo "== machine"
echo "$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), $(nproc) cores, $(free -g | awk '/Mem:/{print $2}') GiB, Linux $(uname -r), $(rustc --version)"

echo "load average at start: $(cut -d" " -f1-3 /proc/loadavg) (other work on the machine skews wall-clock figures)"
echo "== build (release)"
cargo build --release --workspace --bins --features zenoh -q
cargo build --release -p transport-ipc --example ipc_pingpong -q
[ "${ONLY:-}" = placement ] || cargo bench -p coordinator --bench engine --no-run -q 2>/dev/null || cargo bench -p coordinator --bench engine --no-run

if [ "${ONLY:-}" != placement ]; then
echo
echo "== engine: module-steps/s beside the floor loop (one core: taskset -c 0)"
if [ "$QUICK" = 1 ]; then export BENCH_MS=250; fi
if [ "${DIVAN:-0}" = 1 ]; then
    taskset -c 0 cargo bench -p coordinator --bench engine -q 2>/dev/null | tee "$OUT/engine.txt"
else
    BENCH_SUMMARY_ONLY=1 taskset -c 0 cargo bench -p coordinator --bench engine -q 2>/dev/null | tee "$OUT/engine.txt"
fi
fi

# CPU seconds (all threads) of a process, from /proc/PID/task/*/schedstat (ns on CPU).
cpu_ns() {
    local pid=$1 total=0 t
    for t in /proc/"$pid"/task/*/schedstat; do
        [ -r "$t" ] || continue
        total=$((total + $(cut -d' ' -f1 "$t" 2>/dev/null || echo 0)))
    done
    echo "$total"
}
rss_kb() { awk '/VmRSS/{print $2}' /proc/"$1"/status 2>/dev/null || echo 0; }
children_named() { # pids of processes named $2 whose parent is $1
    local parent=$1 name=$2 p
    for p in $(pgrep -P "$parent" 2>/dev/null); do
        [ "$(cat /proc/"$p"/comm 2>/dev/null)" = "$name" ] && echo "$p"
    done
    return 0
}

# The last core of a core list (`0-1,4` -> 4).
last_core() { echo "$1" | tr ',' '\n' | tail -1 | sed 's/.*-//'; }
ALLOWED=$(awk '/Cpus_allowed_list/{print $2}' /proc/self/status)
CORE=$(last_core "$ALLOWED")
load() { cut -d" " -f1 /proc/loadavg; }

echo
echo "== placement: where the processes run (cores allowed: $ALLOWED)"
echo "  one-core: every process on core $CORE (the ping-pong: --place one-core; the swarm: --placement $CORE)"
echo "  spread:   the ping-pong's world on the first core, its agent on the last (a wake-up across cores"
echo "            every message); the swarm: --placement spread (every core, the kernel places them)"
echo "  load: the 1-minute load average just before each figure (other processes on the machine)"

echo
echo "== two-process ping-pong, the swarm's turn pattern (a look and its plan in turns: one hot frame each way, same recv slices)"
PP_ROUNDS=100000
PP_SPREAD_ROUNDS=20000
if [ "$QUICK" = 1 ]; then PP_ROUNDS=30000; PP_SPREAD_ROUNDS=5000; fi
declare -A PP PPLOAD
printf '%10s %7s %16s %10s %6s\n' placement layout "round trips/s" "us/trip" load
for place in one-core spread; do
    rounds=$PP_ROUNDS
    [ "$place" = spread ] && rounds=$PP_SPREAD_ROUNDS
    for n in 6 20 70; do
        l=$(load)
        line=$("$B/examples/ipc_pingpong" "$rounds" --agents "$n" --idle 0.2 --place "$place" | tee -a "$OUT/pingpong-$place.txt" | grep '^\[transport\]')
        rate=$(echo "$line" | sed -E 's/.*: ([0-9]+) round trips\/s.*/\1/')
        PP[$place.$n]=$rate
        PPLOAD[$place.$n]=$l
        awk -v p="$place" -v n="$n" -v r="$rate" -v l="$l" 'BEGIN{printf "%10s %7d %16d %10.2f %6s\n", p, n, r, 1e6/r, l}'
    done
done
for k in 6 70; do
    l=$(load)
    line=$("$B/examples/ipc_pingpong" $((PP_ROUNDS / k)) --fanout "$k" --place one-core | tee -a "$OUT/pingpong-fanout.txt" | grep '^\[fanout')
    echo "  a fan-out (the batched rounds' pattern), one core (load $l): $line"
done
# The event that wakes a process: the transport's futex (transport-ipc/src/futex_event.rs)
# against iceoryx2's own unix datagram socket, on bare ports, in turn (three pairs).
echo "  bare iceoryx2 ports, one core: the futex event against iceoryx2's unix socket event"
for pair in 1 2 3; do
    l=$(load)
    fx=$("$B/examples/ipc_pingpong" "$PP_ROUNDS" --raw --events futex --idle 0.2 --place one-core | tee -a "$OUT/pingpong-raw.txt" | grep '^\[raw iceoryx2')
    so=$("$B/examples/ipc_pingpong" "$PP_ROUNDS" --raw --events socket --idle 0.2 --place one-core | tee -a "$OUT/pingpong-raw.txt" | grep '^\[raw iceoryx2')
    us() { echo "$1" | sed -E 's/.*mean RTT ([0-9.]+) us.*/\1/'; }
    awk -v f="$(us "$fx")" -v s="$(us "$so")" -v l="$l" -v p="$pair" \
        'BEGIN{printf "    pair %d: futex %.2f us, socket %.2f us per round trip: socket/futex %.2f (load %s)\n", p, f, s, s/f, l}'
done

echo
echo "== swarm by placement (coordinator swarm, synchronous pooled GAPS, T = 50), against the same placement's ping-pong"
declare -A EPIS=([6]=300 [20]=80 [70]=20)
if [ "$QUICK" = 1 ]; then EPIS=([6]=100 [20]=30 [70]=8); fi
printf '%10s %7s %9s %11s %9s %12s %10s %6s\n' placement agents episodes episodes/s us/turn "us/ping-pong" turn/trip load
declare -A SW_US SW_EPS
for place in one-core spread; do
    arg=$place
    [ "$place" = one-core ] && arg=$CORE
    for n in 6 20 70; do
        dir="$OUT/swarm$n-$place"
        rm -rf "$dir"
        l=$(load)
        "$B/coordinator" swarm --modules "$n" --episodes "${EPIS[$n]}" --seed 1 --placement "$arg" --out "$dir" >"$OUT/swarm$n-$place.log" 2>&1
        per=$(awk -F, '$1=="per_episode"{print $2}' "$dir/timings.csv")
        awk -v p="$place" -v n="$n" -v e="${EPIS[$n]}" -v per="$per" -v pp="${PP[$place.$n]}" -v l="$l" 'BEGIN{
            us=per*1e6/(n*50); trip=1e6/pp;
            printf "%10s %7d %9d %11.1f %9.2f %12.2f %10.2f %6s\n", p, n, e, 1/per, us, trip, us/trip, l }'
        SW_US[$place.$n]=$(awk -v n="$n" -v per="$per" 'BEGIN{print per*1e6/(n*50)}')
        SW_EPS[$place.$n]=$(awk -v per="$per" 'BEGIN{print 1/per}')
    done
    # the swarm's curve does not depend on where it ran
    cmp -s "$OUT/swarm6-$place/curve.csv" "$OUT/swarm6-one-core/curve.csv" ||
        echo "  !! swarm6-$place/curve.csv differs from swarm6-one-core/curve.csv"
done
echo "  time per turn: the episode's wall time (learning and control messages included) / (agents x 50)"

echo
echo "== one core: an episode's fixed cost and a turn's own cost (the same swarm at T = 25 and T = 100)"
printf '%7s %14s %14s %18s %12s %10s %6s\n' agents "ms/ep (T=25)" "ms/ep (T=100)" "fixed ms/episode" "us/turn" turn/trip load
declare -A FIX_EP=([6]=300 [70]=10)
if [ "$QUICK" = 1 ]; then FIX_EP=([6]=100 [70]=4); fi
for n in 6 70; do
    l=$(load)
    declare -A PER=()
    for t in 25 100; do
        dir="$OUT/swarm$n-T$t"
        rm -rf "$dir"
        "$B/coordinator" swarm --modules "$n" --episodes "${FIX_EP[$n]}" --steps "$t" --seed 1 --placement "$CORE" --out "$dir" >"$OUT/swarm$n-T$t.log" 2>&1
        PER[$t]=$(awk -F, '$1=="per_episode"{print $2}' "$dir/timings.csv")
    done
    awk -v n="$n" -v a="${PER[25]}" -v b="${PER[100]}" -v pp="${PP[one-core.$n]}" -v l="$l" 'BEGIN{
        turn=(b-a)/(75*n); fixed=a-25*n*turn;
        printf "%7d %14.2f %14.2f %18.2f %12.2f %10.2f %6s%s\n", n, a*1e3, b*1e3, fixed*1e3, turn*1e6, turn*pp, l,
            (fixed < 0 ? "  (a negative fixed cost: the two runs saw different loads; no figure)" : "") }'
done
echo "  fixed: RunEpisode, EpisodeDone, the agents' learning messages (EpisodeEnd, Counts, PooledUpdate, Updated),"
echo "  the update itself and each module's first Look and its Table; us/turn: what one more turn costs (the"
echo "  swarm's default rounds, --rounds plans: a planned action taken with no message, or a Look and its Plan"
echo "  at a view the module's table lacks)"
echo
echo "== targets (one core)"
verdict() { awk -v v="$1" -v t="$2" -v dir="$3" 'BEGIN{ ok = (dir == "min") ? v >= t : v <= t; print (ok ? "met" : "NOT met") }'; }
e6=${SW_EPS[one-core.6]}; e70=${SW_EPS[one-core.70]}
echo "  6 agents >= 400 episodes/s: $(printf %.1f "$e6") -> $(verdict "$e6" 400 min)"
echo "  70 agents >= 20 episodes/s: $(printf %.1f "$e70") -> $(verdict "$e70" 20 min)"
for n in 6 20 70; do
    r=$(awk -v us="${SW_US[one-core.$n]}" -v pp="${PP[one-core.$n]}" 'BEGIN{printf "%.2f", us*pp/1e6}')
    echo "  $n agents, a turn <= 1.5 same-core ping-pong round trips: $r -> $(verdict "$r" 1.5 max)"
done

if [ "${ONLY:-}" = placement ]; then
    echo "raw outputs in $OUT/"
    exit 0
fi

echo
echo "== 70 agents: RSS and CPU of the processes, and an idle agent (coordinator stopped)"
dir="$OUT/swarm70-mem"
rm -rf "$dir"
"$B/coordinator" swarm --modules 70 --episodes 100000 --seed 1 --out "$dir" >"$OUT/swarm70-mem.log" 2>&1 &
coord=$!
agents=""
for _ in $(seq 1 100); do
    sleep 0.2
    agents=$(children_named "$coord" agent)
    [ "$(echo "$agents" | wc -w)" -ge 70 ] && [ -n "$(children_named "$coord" world-server)" ] && break
done
world=$(children_named "$coord" world-server)
sleep 3 # let episodes run
a0=$(echo "$agents" | head -1)
rss_sum=0
for p in $agents; do rss_sum=$((rss_sum + $(rss_kb "$p"))); done
echo "  RSS while learning: world-server $(rss_kb "$world") kB, one agent $(rss_kb "$a0") kB (mean of 70: $((rss_sum / 70)) kB), coordinator $(rss_kb "$coord") kB"
# busy CPU: over 2 s of learning
w0=$(cpu_ns "$world"); g0=$(cpu_ns "$a0"); c0=$(cpu_ns "$coord"); t0=$(date +%s%N)
sleep 2
w1=$(cpu_ns "$world"); g1=$(cpu_ns "$a0"); c1=$(cpu_ns "$coord"); t1=$(date +%s%N)
awk -v w=$((w1 - w0)) -v g=$((g1 - g0)) -v c=$((c1 - c0)) -v t=$((t1 - t0)) 'BEGIN{
    printf "  CPU while learning (share of one core): world-server %.1f%%, one agent %.2f%%, coordinator %.1f%%\n", 100*w/t, 100*g/t, 100*c/t }'
# idle: stop the coordinator (between or inside an episode the world finishes it and waits)
kill -STOP "$coord"
sleep 3.5 # past the agents' 2 s orphan-check threshold: the steady idle state
g0=$(cpu_ns "$a0"); w0=$(cpu_ns "$world"); t0=$(date +%s%N)
sleep 4
g1=$(cpu_ns "$a0"); w1=$(cpu_ns "$world"); t1=$(date +%s%N)
all=0
for p in $agents; do all=$((all + $(cpu_ns "$p"))); done
kill -CONT "$coord"
awk -v g=$((g1 - g0)) -v w=$((w1 - w0)) -v t=$((t1 - t0)) 'BEGIN{
    printf "  idle (no traffic, 4 s): one agent %.3f%% of a core, world-server %.3f%%\n", 100*g/t, 100*w/t }'
kill -INT "$coord" 2>/dev/null || true
wait "$coord" 2>/dev/null || true

echo
echo "== growth of a round's cost with N"
printf '%7s %16s %16s\n' N "engine us/round" "swarm us/round (one core)"
awk '/^ *[0-9]+ /{print $1, $6}' "$OUT/engine.txt" >"$OUT/engine-rounds.txt"
while read -r n r; do
    s=${SW_US[one-core.$n]:-}
    if [ -n "$s" ]; then s=$(awk -v s="$s" -v n="$n" 'BEGIN{printf "%.1f", s*n}'); else s=-; fi
    printf '%7s %16s %16s\n' "$n" "$r" "$s"
done <"$OUT/engine-rounds.txt"
bench_checkpoints
bench_transport

echo
echo "raw outputs in $OUT/"
