#!/usr/bin/env bash
# On the GPU machine, after the parts of tools/gpu_bundle.sh are copied to /tmp/bwhl (bench) or
# /tmp/swhl (full): unpack the site once, then, as the variables ask (writes under $OUT):
#   BENCH=1   tools/bench_scale.py together and tools/bench.py --protocol full --protocol-only
#             (the job beside the bench, kernels cached), tools/timeline.py of `reproduce`, then one profiled `reproduce`
#             ($OUT/bench.tgz: the tables, JSON and the profile)
#   WARM=1    (full) a 64-world `fetch`, after the benchmarks, to compile mujoco_warp's kernels
#             (about 190 s; beside the benchmarks it would share the cores with their timings)
#   TESTS=1   the CUDA tests (pytest -k "cuda or devices", Fetch's left out; $OUT/tests.txt), then
#             `warp-sro reproduce --device cuda` twice: with an empty kernel cache and with it filled
#             ($OUT/reproduce.txt: the wall times), and option learning per map (tools/bench.py
#             --options-per-map; $OUT/options_per_map.txt)
#   STUDY=1   (full) the grid sweeps of the study, tie_cap and axes, at the full protocol and at
#             100 pairs, into /tmp/study/<spec>_<gpu> and <spec>_<gpu>_p100; $OUT/study.tgz holds them
#   SEEDS=0,1 (full) `warp-sro sweep fetch_seeds` over those seeds into /tmp/sweeps/fetch_<gpu>_s0_1,
#             stopped after LIMIT s (default 540); $OUT/sweeps.tgz holds the folders (no weights)
#   CHECK=1   what issue 37 asks of one H100, in one call ($OUT/check.txt, and $OUT/check.tgz with the
#             logs, bench.json and timeline.json): the CUDA tests but Fetch's, `reproduce --device cuda`
#             with an empty and a filled kernel cache, tools/bench.py --protocol full --protocol-only
#             --latency (the kernels in memory, and the latency floor beside the SMDP step) beside it,
#             tools/timeline.py of the cached reproduce, and the tie_cap sweep at 500 pairs against
#             its largest trial (CHECK_TESTS=0: the same without the tests)
#   FETCH=1   (full) tools/fetch_determinism.py on cuda (both opt.deterministic settings; $OUT/fetch.txt),
#             stopped after LIMIT s (default 540): mujoco_warp's first compilation takes minutes
#   FETCH_TESTS=1 (full) the Fetch CUDA tests ($OUT/fetch_tests.txt), in the call after FETCH=1
#   bash tools/gpu_run.sh                       e.g. BENCH=1 WARM=1 bash tools/gpu_run.sh
set -uo pipefail
T0=$(date +%s)
say() { echo "[$(( $(date +%s) - T0 ))s] $*"; }
kind=$([ -d /tmp/swhl ] && echo s || echo b)
site=/tmp/${kind}site
if [ ! -f "$site/.ok" ]; then
  mkdir -p "$site" && cat $(ls /tmp/${kind}whl/${kind}part.* | sort) | xz -dc | tar -x -C "$site" && touch "$site/.ok"
  say "unpacked into $site"
fi
ln -sfn "$PWD/kernels" warp_sro/kernels  # the package maps warp_sro.kernels to kernels/
export PYTHONPATH=$site:$PWD WARP_CACHE_PATH=/tmp/warpcache
python3 -c "import warp, tyro; warp.init()" 2>&1 | tail -2
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
# `warp-sro reproduce --device cuda` with an empty kernel cache, then with it filled: the wall times
# appended to the file $1, the cached run's report.md as $OUT/report_cuda.md
reproduce_twice() {
  for cache in empty filled; do
    [ "$cache" = empty ] && rm -rf /tmp/warpcache_rp
    t=$(date +%s.%N)
    WARP_CACHE_PATH=/tmp/warpcache_rp python3 -m warp_sro.cli reproduce --device cuda --no-rrd --quiet --force \
      --out /tmp/rp_$cache > "$OUT/reproduce_$cache.log" 2>&1
    rc=$?
    echo "reproduce --device cuda, kernel cache $cache: $(python3 -c "import time; print(f'{time.time() - $t:.1f}')") s (rc $rc)" \
      | tee -a "$1"
  done
  cp /tmp/rp_filled/report.md "$OUT/report_cuda.md" 2>/dev/null
}
if [ "${TESTS:-0}" = 1 ]; then
  say "CUDA tests"
  timeout 300 python3 -m pytest -q -p no:cacheprovider tests -k "cuda or devices" --ignore=tests/fetch/test_fetch_env.py \
    --ignore=tests/fetch/test_fetch_learning.py > "$OUT/tests.txt" 2>&1
  say "tests rc=$?"; tail -5 "$OUT/tests.txt"
  reproduce_twice "$OUT/reproduce.txt"
  say "option learning per map"
  python3 tools/bench.py --devices cuda --options-per-map --protocol-only --out /tmp/bo > "$OUT/options_per_map.txt" 2>&1
  tail -5 "$OUT/options_per_map.txt"
fi
if [ "${CHECK:-0}" = 1 ]; then
  export PYTHONUNBUFFERED=1
  if [ "${CHECK_TESTS:-1}" = 1 ]; then
    say "CUDA tests (Fetch's apart)"
    timeout 300 python3 -m pytest -q -p no:cacheprovider tests -k "cuda or devices" --ignore=tests/fetch/test_fetch_env.py \
      --ignore=tests/fetch/test_fetch_learning.py --ignore=tests/fetch/test_fetch_gym.py > "$OUT/tests.txt" 2>&1
    say "tests rc=$?"; tail -3 "$OUT/tests.txt" | tee -a "$OUT/check.txt"
  fi
  reproduce_twice "$OUT/check.txt"
  say "bench.py --protocol full (kernels in memory)"
  mkdir -p "$OUT/check"
  WARP_CACHE_PATH=/tmp/warpcache_rp python3 tools/bench.py --devices cuda --protocol full --protocol-only --latency \
    --out "$OUT/check" > "$OUT/bench.txt" 2>&1
  grep -E "total|floor|chase|SMDP" "$OUT/bench.txt" | tee -a "$OUT/check.txt"
  say "timeline of the cached reproduce"
  WARP_CACHE_PATH=/tmp/warpcache_rp python3 tools/timeline.py --out "$OUT/check" -- reproduce --device cuda --no-rrd \
    --quiet --force --out /tmp/rp_tl > "$OUT/timeline.txt" 2>&1
  grep -E "^ +[0-9.]+ +[0-9.]+ +[0-9.]+ +(import|warp|jobs.launch|evaluate.prepare|painter|reproduce|evaluator.Together.run)" \
    "$OUT/timeline.txt" | head -20 | tee -a "$OUT/check.txt"
  tail -2 "$OUT/timeline.txt" | tee -a "$OUT/check.txt"
  say "sweep tie_cap at 500 pairs"
  sed -e 's/^name = .*/name = "tie_cap_check"/' warp_sro/jobs/studies/tie_cap.toml > /tmp/tie_cap_check.toml
  t=$(date +%s.%N)
  WARP_CACHE_PATH=/tmp/warpcache_rp timeout 400 python3 -m warp_sro.cli sweep /tmp/tie_cap_check.toml \
    --out /tmp/study/tie_cap_check --device cuda --set pairs=500 --no-rrd --quiet > "$OUT/sweep.log" 2>&1
  rc=$?
  python3 - "$t" "$rc" <<'PY' | tee -a "$OUT/check.txt"
import pathlib, sys, time
wall = time.time() - float(sys.argv[1])
# a trial's wall time: from its config.json (written at its start) to its status.json (its end)
trials = [(p.parent / "status.json").stat().st_mtime - p.stat().st_mtime
          for p in pathlib.Path("/tmp/study/tie_cap_check").rglob("config.json") if (p.parent / "verdicts.json").exists()]
big = max(trials, default=float("nan"))
print(f"sweep tie_cap --set pairs=500: {wall:.1f} s (rc {sys.argv[2]}), {len(trials)} trials, the largest {big:.1f} s: "
      f"{wall / big:.2f}x")
PY
  mv "$OUT"/*.log "$OUT"/tests.txt "$OUT"/bench.txt "$OUT"/timeline.txt "$OUT/check/" 2>/dev/null
  tar czf "$OUT/check.tgz" -C "$OUT" check && rm -rf "$OUT/check"  # few files back (the transfer's limit)
fi
if [ "${FETCH:-0}" = 1 ]; then
  export PYTHONUNBUFFERED=1
  say "Fetch determinism on cuda (mujoco_warp's first compilation: over 5 minutes with mujoco-warp 4.2.0)"
  timeout "${LIMIT:-540}" python3 tools/fetch_determinism.py --device cuda --worlds 64 --steps 20 --out "$OUT" \
    > "$OUT/fetch.txt" 2>&1
  say "determinism rc=$?"; tail -8 "$OUT/fetch.txt"
fi
if [ "${FETCH_TESTS:-0}" = 1 ]; then  # the next call, while the machine (and /tmp/warpcache) is kept
  export PYTHONUNBUFFERED=1
  say "Fetch CUDA tests"
  timeout "${LIMIT:-540}" python3 -m pytest -q -p no:cacheprovider tests/fetch/test_fetch_env.py tests/fetch/test_fetch_gym.py \
    tests/fetch/test_fetch_learning.py -k cuda > "$OUT/fetch_tests.txt" 2>&1
  say "fetch tests rc=$?"; tail -5 "$OUT/fetch_tests.txt"
fi
if [ "${BENCH:-0}" = 1 ]; then
  mkdir -p "$OUT/bench"
  say "bench_scale together"
  python3 tools/bench_scale.py together --protocol full --device cuda --out "$OUT/bench" > "$OUT/bench/together.txt" 2>&1
  say "timeline of reproduce"
  python3 tools/timeline.py --out "$OUT/bench" -- reproduce --device cuda --no-rrd --quiet --force --out /tmp/rp_tl \
    > "$OUT/bench/timeline.txt" 2>&1
  say "bench.py --protocol full"
  python3 tools/bench.py --devices cuda --protocol full --protocol-only --out "$OUT/bench" > "$OUT/bench/bench.txt" 2>&1
  say "profiled reproduce"
  python3 -m cProfile -o "$OUT/bench/reproduce.prof" -m warp_sro.cli reproduce --device cuda --no-rrd --quiet --force \
    --out /tmp/rp > "$OUT/bench/reproduce.log" 2>&1
  python3 -c "import pstats; p = pstats.Stats('$OUT/bench/reproduce.prof'); p.sort_stats('tottime').print_stats(22); \
p.sort_stats('cumulative').print_stats(60); p.print_callers(r'zlib.crc32|tobytes|_linalg.py:[0-9]*.(inv|eigh)|context.py:[0-9]*.copy.')" > "$OUT/bench/profile.txt" 2>&1
  for f in "$OUT"/bench/timeline.txt "$OUT"/bench/together.txt "$OUT"/bench/bench.txt; do echo "== $f"; tail -${TAIL:-12} "$f"; done
  tar czf "$OUT/bench.tgz" -C "$OUT" bench && rm -rf "$OUT/bench"  # one file back, not one per output
fi
# after the benchmarks, so that its compile does not share the machine's cores with their timings
if [ "${WARM:-0}" = 1 ]; then
  say "fetch warm-up (mujoco_warp's compile)"
  python3 -m warp_sro.cli fetch --worlds 64 --sf-steps 20 --sf.updates 10 --ppo-steps 6400 \
    --device cuda --no-rrd --quiet --force --out /tmp/fwarm > "$OUT/fwarm.log" 2>&1
  say "fetch warm-up rc=$?"
fi
gpu=$(nvidia-smi --query-gpu=name --format=csv,noheader | head -1 | grep -o 'H[0-9]00' | tr 'H' 'h')
if [ "${STUDY:-0}" = 1 ]; then
  for spec in tie_cap axes; do
    for pairs in 500 100; do
      name="${spec}_${gpu}$([ "$pairs" = 100 ] && echo _p100)"
      sed -e "s/^name = .*/name = \"$name\"/" "warp_sro/jobs/studies/$spec.toml" > "/tmp/$name.toml"
      say "sweep $name"
      timeout "${LIMIT:-300}" python3 -m warp_sro.cli sweep "/tmp/$name.toml" --out "/tmp/study/$name" --device cuda \
        --set pairs=$pairs --no-rrd --quiet > "$OUT/$name.log" 2>&1
      say "sweep rc=$?"
    done
  done
  tar czf "$OUT/study.tgz" --exclude="*.rrd" --exclude="*.npz" -C /tmp/study .
fi
if [ -n "${SEEDS:-}" ]; then
  name="fetch_${gpu}_s$(echo "$SEEDS" | tr ',' '_')"
  sed -e "s/^seed = .*/seed = [$SEEDS]/" -e "s/^name = .*/name = \"$name\"/" warp_sro/jobs/studies/fetch_seeds.toml > "/tmp/$name.toml"
  say "sweep $name"
  timeout "${LIMIT:-540}" python3 -m warp_sro.cli sweep "/tmp/$name.toml" --out "/tmp/sweeps/$name" --device cuda \
    --no-rrd --quiet > "$OUT/$name.log" 2>&1
  say "sweep rc=$?"
  tar czf "$OUT/sweeps.tgz" --exclude="*.pt" --exclude="*.rrd" --exclude="*.npz" -C /tmp/sweeps .
fi
say "end"
