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
#   mean ± std over the seeds. Three sets of flight tables, all with the thesis's sensors:
#   1. the accelerometer calibrated before each flight by the simulated pre-flight procedure
#      (`--accel-calibration simulated`, the default of `estimator flights`: twelve static
#      poses and a level trim with the same sensor model, its own noise; residual ≈ 1–2 mg);
#   2. the raw accelerometer (`--accel-calibration none`: Table 4.4's bias and the printed S_a
#      reach the filters, ≈ 2.9° of apparent tilt at rest);
#   3. clean only, the ideal reference: a perfectly calibrated accelerometer
#      (estimator/profiles/thesis_calibrated.toml, no residual at all).
#   VQF on every flight gets the same samples (examples/flights_csv.rs writes them as CSV with
#   the same calibration, scripts/vqf_flights.py scores VQF).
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
decl=$("$root/target/release/examples/flights_csv" "$csv" "$seeds" - simulated)
csv_raw=$root/target/flights_csv_raw
rm -rf "$csv_raw"
"$root/target/release/examples/flights_csv" "$csv_raw" "$seeds" - none >/dev/null
csv_ideal=$root/target/flights_csv_ideal
rm -rf "$csv_ideal"
"$root/target/release/examples/flights_csv" "$csv_ideal" "$seeds" estimator/profiles/thesis_calibrated.toml none >/dev/null
calib=$("$bin" flights --seeds "$seeds" --flights 1 --filters nlcf 2>&1 >/dev/null | sed -n 's/^accelerometer: //p')

# flight_tables TITLE CSV_DIR SCENARIOS... -- ESTIMATOR_FLIGHTS_ARGS...
flight_tables() {
  local title=$1 dir=$2
  shift 2
  local scenarios=()
  while [ "$1" != -- ]; do scenarios+=("$1"); shift; done
  shift
  echo "$title"
  for sc in "${scenarios[@]}"; do
    echo
    echo "Scenario \`$sc\`:"
    echo
    echo '```text'
    "$bin" flights --seeds "$seeds" --settle-s 10 --scenario "$sc" --flights 1,2,3,turn,climb "$@" 2>/dev/null |
      sed -n '/^RMS/,$p' | sed '1d;/^$/d' |
      "$root/.venv/bin/python" estimator/scripts/vqf_flights.py "$dir" "$decl" 10 "$sc"
    echo '```'
  done
}

{
  echo "### BROAD (ten trials, settings \`broad\`, mean RMSE of the ten trials, degrees)"
  echo
  echo "$broad"
  echo
  echo "### Simulated flights (settings \`thesis\`, RMS error in degrees, mean ± std over $seeds seeds, first 10 s excluded)"
  echo
  echo "Column \`vqf\`: VQF 2.1 (9-D, its defaults; IMU and magnetometer only, no GPS or airspeed input) on the same"
  echo "samples, its magnetic north turned to true north by the site's declination."
  echo
  flight_tables "#### Thesis sensors, accelerometer calibrated before flight (\`--accel-calibration simulated\`, the default)" \
    "$csv" clean vibration magnet gps-outage -- --accel-calibration simulated
  echo
  echo "The calibration: $calib."
  echo
  flight_tables "#### Thesis sensors, accelerometer not calibrated (\`--accel-calibration none\`: Table 4.4's bias and the printed S_a reach the filters)" \
    "$csv_raw" clean vibration magnet gps-outage -- --accel-calibration none
  echo
  flight_tables "#### Ideal reference: accelerometer perfectly calibrated (profile \`estimator/profiles/thesis_calibrated.toml\`, \`--accel-calibration none\`)" \
    "$csv_ideal" clean -- --accel-calibration none --profile estimator/profiles/thesis_calibrated.toml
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
