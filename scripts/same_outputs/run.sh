#!/usr/bin/env bash
# The outputs of 23 study, generation, demo and loop configurations, to compare two versions of the code bit for bit:
#   PYTHONPATH=OLD/src scripts/same_outputs/run.sh A; scripts/same_outputs/run.sh B; python scripts/same_outputs/compare.py A B
# usage: run.sh OUTDIR   (run from the repo root)
set -uo pipefail
OUT=$1; rm -rf "$OUT"; mkdir -p "$OUT"
P=.venv/bin/prefnav
export XLA_FLAGS="--xla_force_host_platform_device_count=1"
run() { local name=$1; shift; echo "== $name: $*" >> "$OUT/log.txt"; "$@" >> "$OUT/log.txt" 2>&1; echo "rc=$?" >> "$OUT/log.txt"; }
run gen_smoke $P generate --preset smoke --seed 3 --out "$OUT/T"
run gen_paper $P generate --n 12 --seed 3 --protocol paper --out "$OUT/Tp"
run gen_designed $P generate --n 30 --seed 5 --out "$OUT/Td"
T="$OUT/Td"
run l_default $P learn --trajectories $T --out "$OUT/l_default" --queries 8 --seed 1
run l_rate $P learn --trajectories $T --out "$OUT/l_rate" --optimizer information_rate --stop-at 0.8 --max-queries 20 --seed 2 --true-weights cautious
run l_batch $P learn --trajectories $T --out "$OUT/l_batch" --queries 6 --batch-size 3 --batch-method medoids --seed 3
run l_weak $P learn --trajectories $T --out "$OUT/l_weak" --queries 6 --weak --seed 4
run l_metro $P learn --trajectories $T --out "$OUT/l_metro" --queries 6 --belief metropolis --seed 5
run l_ref $P learn --trajectories $T --out "$OUT/l_ref" --queries 6 --belief reference --optimizer expected_cosine --seed 6
run l_thompson $P learn --trajectories $T --out "$OUT/l_thompson" --queries 6 --optimizer thompson --seed 7
run l_vr $P learn --trajectories $T --out "$OUT/l_vr" --queries 6 --optimizer volume_removal --no-identify --seed 8
run l_rand $P learn --trajectories $T --out "$OUT/l_rand" --queries 6 --optimizer random --sign-prior 4 --seed 9
run l_noscale $P learn --trajectories "$OUT/Tp" --out "$OUT/l_noscale" --queries 6 --no-scaling --scaling std --seed 10
run l_syn $P learn --synthetic 30 --dim 4 --out "$OUT/l_syn" --queries 6 --max-appearances 2 --seed 11 --true-weights random
run l_sign $P learn --trajectories $T --out "$OUT/l_sign" --optimizer sign_information_rate --queries 6 --true-weights hurried --seed 12
run l_resume1 $P learn --trajectories $T --out "$OUT/l_resume" --queries 5 --seed 13
run l_resume2 $P learn --out "$OUT/l_resume" --resume
run l_smoke $P learn --trajectories "$OUT/T" --out "$OUT/l_smoke" --queries 4 --beta 2 --samples 300 --seed 14
run api .venv/bin/python "$(dirname "$0")/api.py" "$OUT/api.json"
run demo $P demo --preset smoke --out "$OUT/demo" --seed 2
run loop $P loop --preset smoke --out "$OUT/loop" --seed 3 --rounds 1
run check $P check "$OUT/l_default"
run check_demo $P check "$OUT/demo/preference"
