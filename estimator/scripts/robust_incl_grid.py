#!/usr/bin/env python3
"""The robust filter's existing settings chosen for BROAD inclination instead of total, with a
leave-one-trial-out score (ROBUST.md, "What did not help", session 4).

usage: robust_incl_grid.py DATA_DIR [--bin PATH]
  PATH: the robust_broad example binary (default target/release/examples/robust_broad; build it
  with `cargo build -p estimator --release --example robust_broad`). Runs one grid point at a
  time (one process). Prints the best points on all ten trials and the leave-one-out figure:
  for each trial, the grid point with the best mean inclination on the other nine, scored on
  that trial."""
import argparse, itertools, os, subprocess, sys, tempfile
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', '..', '..',
                                'shared', 'tools'))
sys.path.insert(0, '/work/shared/tools')
import broad_eval as be  # noqa: E402

GRID = dict(motion_speed_m_s=[0.1, 0.15, 0.2, 0.3], motion_speed_corr_s=[0.5, 1.0, 2.0, 4.0],
            gyro_scale_uncertainty=[0.0005, 0.001, 0.002])


def score(data, est):
    out = []
    for imu_path in sorted(p for p in os.listdir(data) if p.endswith('.imu.csv.gz')):
        trial = imu_path.replace('.imu.csv.gz', '')
        _, truth = be.read_csv(f'{data}/{trial}.truth.csv.gz')
        _, q = be.read_csv(f'{est}/{trial}.quat.csv')
        s = be.score(q[:, 1:5], truth[:, 1:5], truth[:, 5] > 0.5)
        out.append((s['total_deg'], s['inclination_deg']))
    return np.array(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('data')
    ap.add_argument('--bin', default='target/release/examples/robust_broad')
    a = ap.parse_args()
    keys = list(GRID)
    points, results = [], []
    with tempfile.TemporaryDirectory() as est:
        for values in itertools.product(*GRID.values()):
            args = [f'{k}={v}' for k, v in zip(keys, values)]
            subprocess.run([a.bin, a.data, est, *args], check=True, stderr=subprocess.DEVNULL)
            points.append(values)
            results.append(score(a.data, est))
            print(' '.join(args), 'total %.3f incl %.3f' % tuple(results[-1].mean(0)), flush=True)
    r = np.array(results)  # point, trial, (total, inclination)
    order = np.argsort(r[:, :, 1].mean(1))
    print('best on all ten trials:')
    for i in order[:5]:
        print('  ', dict(zip(keys, points[i])), 'total %.3f incl %.3f' % tuple(r[i].mean(0)))
    held = []
    for k in range(r.shape[1]):
        j = np.argmin(np.delete(r[:, :, 1], k, axis=1).mean(1))
        held.append(r[j, k])
    print('leave-one-trial-out: total %.3f incl %.3f' % tuple(np.mean(held, axis=0)))


if __name__ == '__main__':
    main()
