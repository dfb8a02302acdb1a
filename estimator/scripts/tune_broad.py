#!/usr/bin/env python3
"""Grid search of one filter's noise settings over all ten BROAD trials at once.

usage: tune_broad.py FILTER [--data DIR] [--bin PATH]   (run from the repository root, with the
       venv of broad_table.sh: .venv/bin/python estimator/scripts/tune_broad.py mekf7s)

Every setting is scored by the mean total RMSE of the ten trials (broad_eval.py's metric), so
the chosen values are one setting for all trials, never per trial. The grids are coarse
(factors of ~3); the winners are what FilterSettings::broad() holds.
"""
import argparse, itertools, os, subprocess, sys, tempfile
from concurrent.futures import ThreadPoolExecutor

sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', '..', '..', 'shared', 'tools'))
sys.path.insert(0, '/work/shared/tools')
import broad_eval as be  # noqa: E402

DEG2 = (3.141592653589793 / 180) ** 2

GRIDS = {
    'nlcf': dict(k_p_rad_s=[0.1, 0.3, 1.0], k_i_per_s=[0.0, 0.003, 0.03],
                 mag_weight=[0.1, 0.3, 1.0]),
    'ekf7s': dict(accel_var=[0.1, 0.3, 1.0], heading_var=[0.003, 0.03],
                  gyro_var=[1e-6, 1e-5, 1e-4], bias_var=[1e-12, 1e-10]),
    'mekf4s': dict(accel_var=[0.1, 0.3, 1.0], mag_var=[4.0, 16.0, 64.0],
                   gyro_var=[1e-5, 1e-4, 1e-3]),
    'mekf7s': dict(accel_var=[0.1, 0.3, 1.0], mag_var=[4.0, 16.0, 64.0],
                   gyro_var=[1e-6, 1e-5, 1e-4], bias_var=[1e-12, 1e-10]),
}


def toml_for(filt, p):
    v3 = lambda x: f'[{x}, {x}, {x}]'
    if filt == 'nlcf':
        return f"[nlcf]\nk_p_rad_s = {p['k_p_rad_s']}\nk_i_per_s = {p['k_i_per_s']}\nmag_weight = {p['mag_weight']}\n"
    sec = filt
    out = f'[{sec}]\naccel_var_m2_s4 = {v3(p["accel_var"])}\n'
    if filt == 'ekf7s':
        out += f'heading_var_rad2 = {p["heading_var"]}\n'
    else:
        out += f'mag_var_ut2 = {v3(p["mag_var"])}\n'
    out += f'[{sec}.process]\ngyro_var_rad2_s2 = {v3(p["gyro_var"])}\n'
    out += f'gyro_bias_var_rad2_s2 = {v3(p.get("bias_var", 0.0))}\nreference_dt_s = 0.02\n'
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('filter', choices=sorted(GRIDS))
    ap.add_argument('--data', default='/work/shared/data/broad')
    ap.add_argument('--bin', default='target/release/estimator')
    a = ap.parse_args()
    trials = sorted(f[:-len('.imu.csv.gz')] for f in os.listdir(a.data) if f.endswith('.imu.csv.gz'))
    truth = {t: be.read_csv(f'{a.data}/{t}.truth.csv.gz')[1] for t in trials}
    grid = GRIDS[a.filter]
    keys = list(grid)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for combo in itertools.product(*(grid[k] for k in keys)):
            p = dict(zip(keys, combo))
            cfg = os.path.join(tmp, 'settings.toml')
            with open(cfg, 'w') as f:
                f.write(toml_for(a.filter, p))

            def one(trial):
                out = os.path.join(tmp, f'{trial}.quat.csv')
                subprocess.run([a.bin, 'run', '--filter', a.filter, '--settings', cfg, '--input',
                                f'{a.data}/{trial}.imu.csv.gz', '--output', out], check=True,
                               stderr=subprocess.DEVNULL)
                _, est = be.read_csv(out)
                tr = truth[trial]
                return be.score(est[:, 1:5], tr[:, 1:5], tr[:, 5] > 0.5)['total_deg']

            with ThreadPoolExecutor(2) as ex:
                scores = list(ex.map(one, trials))
            mean = sum(scores) / len(scores)
            results.append((mean, p))
            print(f'{mean:7.2f}  {p}', flush=True)
    results.sort(key=lambda r: r[0])
    print('\nbest:')
    for mean, p in results[:5]:
        print(f'{mean:7.2f}  {p}')


if __name__ == '__main__':
    main()
