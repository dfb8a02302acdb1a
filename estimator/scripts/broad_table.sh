#!/usr/bin/env bash
# Runs every filter on the ten BROAD trials with the `broad` settings preset and scores them
# with ../shared/tools/broad_eval.py, then scores VQF the same way; prints one markdown table
# (mean RMSE of the ten trials, degrees) and leaves per-trial results in $OUT.
#
# usage: estimator/scripts/broad_table.sh [DATA_DIR] [OUT_DIR]
#   DATA_DIR defaults to ../shared/data/broad next to the repository (/work/shared/data/broad),
#   OUT_DIR to target/broad. Needs python3; creates .venv (gitignored) with vqf, numpy, scipy.
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
data=${1:-$root/../shared/data/broad}
[ -d "$data" ] || data=/work/shared/data/broad
out=${2:-$root/target/broad}
eval_py=$data/../../tools/broad_eval.py
[ -f "$eval_py" ] || eval_py=/work/shared/tools/broad_eval.py

venv=$root/.venv
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/python" -c 'import vqf, numpy, scipy' 2>/dev/null || "$venv/bin/pip" install -q vqf numpy scipy

cargo build --release -p estimator --bin estimator
bin=$root/target/release/estimator
filters=$("$bin" list | awk '{print $1}')

mkdir -p "$out"
for f in $filters; do
  mkdir -p "$out/$f"
  for imu in "$data"/*.imu.csv.gz; do
    trial=$(basename "$imu" .imu.csv.gz)
    "$bin" run --filter "$f" --settings broad --input "$imu" --output "$out/$f/$trial.quat.csv" 2>/dev/null
  done
  "$venv/bin/python" "$eval_py" "$data" "$out/$f" --json "$out/$f.json" > "$out/$f.txt"
done
"$venv/bin/python" "$eval_py" "$data" --vqf --json "$out/vqf.json" > "$out/vqf.txt"

"$venv/bin/python" - "$out" $filters <<'PY'
import json, sys
out, names = sys.argv[1], sys.argv[2:]
print('| filter (settings `broad`) | total | heading | inclination |')
print('|---|---|---|---|')
for n in names + ['vqf']:
    m = json.load(open(f'{out}/{n}.json'))['mean']
    label = 'VQF 2.1 (9D, defaults; reference)' if n == 'vqf' else f'`{n}`'
    print(f"| {label} | {m['total_deg']:.2f} | {m['heading_deg']:.2f} | {m['inclination_deg']:.2f} |")
print()
print('Per trial, total RMSE (degrees):')
print()
trials = list(json.load(open(f'{out}/vqf.json'))['trials'])
print('| trial | ' + ' | '.join(names + ['vqf']) + ' |')
print('|---|' + '---|' * (len(names) + 1))
for t in trials:
    row = [json.load(open(f'{out}/{n}.json'))['trials'][t]['total_deg'] for n in names + ['vqf']]
    print(f'| {t} | ' + ' | '.join(f'{v:.2f}' for v in row) + ' |')
PY
