#!/usr/bin/env bash
# CPU time per 9-D sample of VQF's C++ implementation (PyPI `vqf`, its batch loop, which runs
# entirely in C++) and of the robust filter (release build, `robust_broad ... timing`), on the
# same ten BROAD trials, three passes each, measured in the same run on this machine; prints
# both and their ratio. CPU time (process / thread), not wall time, so other jobs on a shared
# machine inflate neither figure much.
#
# usage: estimator/scripts/vqf_vs_robust_timing.sh [DATA_DIR]
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
data=${1:-$root/../shared/data/broad}
[ -d "$data" ] || data=/work/shared/data/broad
venv=$root/.venv
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/python" -c 'import vqf, numpy' 2>/dev/null || "$venv/bin/pip" install -q -r tests/requirements.txt

cargo build --release -p estimator --example robust_broad 2>/dev/null
ours=$("$root/target/release/examples/robust_broad" "$data" "$root/target/timing_unused" timing | tail -1)
ours_us=$(echo "$ours" | sed -n 's/.* \([0-9.]*\) µs CPU per step.*/\1/p')

"$venv/bin/python" - "$data" "$ours_us" <<'PY'
import glob, gzip, sys, time
import numpy as np
import vqf

data, ours_us = sys.argv[1], float(sys.argv[2])
trials = []
for path in sorted(glob.glob(f'{data}/*.imu.csv.gz')):
    with gzip.open(path, 'rt') as f:
        f.readline()
        imu = np.loadtxt(f, delimiter=',')
    ts = float(np.median(np.diff(imu[:, 0])))
    trials.append((ts, np.ascontiguousarray(imu[:, 1:4]), np.ascontiguousarray(imu[:, 4:7]),
                   np.ascontiguousarray(imu[:, 7:10])))
samples = 0
cpu = 0.0
for _ in range(3):
    for ts, gyr, acc, mag in trials:
        f = vqf.VQF(ts)
        t0 = time.process_time()
        out = f.updateBatch(gyr, acc, mag)
        cpu += time.process_time() - t0
        samples += len(gyr)
vqf_us = cpu / samples * 1e6
print(f'VQF 2.1 (C++, updateBatch, 9-D, defaults): {vqf_us:.3f} µs CPU per sample ({samples} samples)')
print(f'robust (Rust, update_imu + attitude, 9-D):  {ours_us:.3f} µs CPU per sample')
print(f'ratio robust / VQF: {ours_us / vqf_us:.2f}')
PY
