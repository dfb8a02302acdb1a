#!/usr/bin/env bash
# Every registered filter (`estimator list`: the thesis's four, mekf7s-tuned and robust) and
# VQF on the ten BROAD trials, then every registered filter on the simulated flights (thesis
# flights 1-3, sustained turn and climb), clean and in each disturbance scenario of
# `estimator::flights::scenario`. Writes one markdown file and prints it.
#
# usage: estimator/scripts/all_filters_table.sh [OUT.md] [SEEDS]
#   OUT.md defaults to target/all_filters_table.md, SEEDS to 5.
#   BROAD data and VQF as in broad_table.sh (/work/shared/data/broad, a .venv with vqf).
#   BROAD: settings preset `broad`. Flights: preset `thesis` (robust gets
#   RobustConfig::thesis_head with the site's declination); RMS error after 10 s of settling,
#   mean ± std over the seeds.
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
md=${1:-$root/target/all_filters_table.md}
seeds=${2:-5}
mkdir -p "$(dirname "$md")"

broad=$(estimator/scripts/broad_table.sh)
bin=$root/target/release/estimator

{
  echo "### BROAD (ten trials, settings \`broad\`, mean RMSE of the ten trials, degrees)"
  echo
  echo "$broad"
  echo
  echo "### Simulated flights (settings \`thesis\`, RMS error in degrees, mean ± std over $seeds seeds, first 10 s excluded)"
  for sc in clean vibration magnet gps-outage; do
    echo
    echo "Scenario \`$sc\`:"
    echo
    echo '```text'
    "$bin" flights --seeds "$seeds" --settle-s 10 --scenario "$sc" --flights 1,2,3,turn,climb 2>/dev/null |
      sed -n '/^RMS/,$p' | sed '1d;/^$/d'
    echo '```'
  done
} >"$md"
cat "$md"
