#!/usr/bin/env bash
# Every registered filter (`estimator list`: the thesis's four, mekf7s-tuned and robust) and
# VQF on the ten BROAD trials, then every registered filter on the simulated flights (thesis
# flights 1-3, sustained turn and climb), clean and in each disturbance scenario of
# `estimator::flights::scenario`. Writes one markdown file and prints it.
#
# usage: estimator/scripts/all_filters_table.sh [OUT.md] [SEEDS]
#   OUT.md defaults to target/all_filters_table.md, SEEDS to 5. With UPDATE_README=1 the
#   output also replaces the block between the all_filters_table markers in
#   estimator/README.md. About 3 minutes on this machine.
#   BROAD data and VQF as in broad_table.sh (/work/shared/data/broad, a .venv with vqf).
#   BROAD: settings preset `broad`. Flights: preset `thesis` (robust gets
#   RobustConfig::thesis_head with the site's declination); RMS error after 10 s of settling,
#   mean ± std over the seeds. The flights again with the accelerometer calibrated
#   (estimator/profiles/thesis_calibrated.toml), and VQF on every flight
#   (examples/flights_csv.rs writes them as CSV, scripts/vqf_flights.py scores VQF).
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
md=${1:-$root/target/all_filters_table.md}
seeds=${2:-5}
mkdir -p "$(dirname "$md")"

broad=$(estimator/scripts/broad_table.sh)
bin=$root/target/release/estimator
cargo build --release -p estimator --example flights_csv 2>/dev/null
csv=$root/target/flights_csv
rm -rf "$csv"
decl=$("$root/target/release/examples/flights_csv" "$csv" "$seeds")
csv_cal=$root/target/flights_csv_calibrated
rm -rf "$csv_cal"
"$root/target/release/examples/flights_csv" "$csv_cal" "$seeds" estimator/profiles/thesis_calibrated.toml >/dev/null

{
  echo "### BROAD (ten trials, settings \`broad\`, mean RMSE of the ten trials, degrees)"
  echo
  echo "$broad"
  echo
  echo "### Simulated flights (settings \`thesis\`, RMS error in degrees, mean ± std over $seeds seeds, first 10 s excluded)"
  echo
  echo "Column \`vqf\`: VQF 2.1 (9-D, its defaults; IMU and magnetometer only, no GPS or airspeed input) on the same"
  echo "samples, its magnetic north turned to true north by the site's declination."
  for sc in clean vibration magnet gps-outage; do
    echo
    echo "Scenario \`$sc\`:"
    echo
    echo '```text'
    "$bin" flights --seeds "$seeds" --settle-s 10 --scenario "$sc" --flights 1,2,3,turn,climb 2>/dev/null |
      sed -n '/^RMS/,$p' | sed '1d;/^$/d' |
      "$root/.venv/bin/python" estimator/scripts/vqf_flights.py "$csv" "$decl" 10 "$sc"
    echo '```'
  done
  echo "### Simulated flights, accelerometer calibrated (profile \`estimator/profiles/thesis_calibrated.toml\`, otherwise as above)"
  for sc in clean vibration magnet gps-outage; do
    echo
    echo "Scenario \`$sc\`:"
    echo
    echo '```text'
    "$bin" flights --seeds "$seeds" --settle-s 10 --scenario "$sc" --flights 1,2,3,turn,climb \
      --profile estimator/profiles/thesis_calibrated.toml 2>/dev/null |
      sed -n '/^RMS/,$p' | sed '1d;/^$/d' |
      "$root/.venv/bin/python" estimator/scripts/vqf_flights.py "$csv_cal" "$decl" 10 "$sc"
    echo '```'
  done
} >"$md"
cat "$md"
if [ "${UPDATE_README:-0}" = 1 ]; then
  python3 - estimator/README.md "$md" <<'PY'
import sys
readme, table = sys.argv[1], open(sys.argv[2]).read()
text = open(readme).read()
begin, end = '<!-- all_filters_table begin -->', '<!-- all_filters_table end -->'
i, j = text.index(begin) + len(begin), text.index(end)
open(readme, 'w').write(text[:i] + '\n' + table.rstrip('\n') + '\n' + text[j:])
PY
fi
