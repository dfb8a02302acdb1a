#!/usr/bin/env python3
"""Where a filter's BROAD inclination error comes from, per trial: its RMS, the share of the
squared error on fast-rotation samples (|gyro| > 2 rad/s, where a few ms of latency between
the IMU and the optical truth matter), the share on strongly accelerated samples
(| |acc| - g | > 2 m/s^2), and the RMS of the slow part (the tilt components of the error
quaternion averaged over 1 s: what a bias or a slowly drifting reference produces).

usage: broad_error_split.py DATA_DIR EST_DIR
  EST_DIR as for broad_eval.py (<trial>.quat.csv, body -> NED). Scored samples are those
  broad_eval.py scores (moving = 1, finite truth)."""
import glob, os, sys
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', '..', '..',
                                'shared', 'tools'))
sys.path.insert(0, '/work/shared/tools')
import broad_eval as be  # noqa: E402


def main():
    data, est = sys.argv[1], sys.argv[2]
    print(f"{'trial':34s} {'incl':>5s} {'fast share':>10s} {'(samples)':>9s} {'accel share':>11s}"
          f" {'slow rms':>8s}")
    for imu_path in sorted(glob.glob(f'{data}/*.imu.csv.gz')):
        trial = os.path.basename(imu_path).replace('.imu.csv.gz', '')
        _, imu = be.read_csv(imu_path)
        _, truth = be.read_csv(f'{data}/{trial}.truth.csv.gz')
        est_path = f'{est}/{trial}.quat.csv'
        if not os.path.exists(est_path):
            continue
        _, q = be.read_csv(est_path)
        q_est = be.normalize(be.qmul(be.Q_ENU_FROM_NED, be.normalize(q[:, 1:5])))
        ok = (truth[:, 5] > 0.5) & np.all(np.isfinite(truth[:, 1:5]), axis=1)
        e = be.normalize(be.qmul(q_est[ok], be.qinv(be.normalize(truth[ok, 1:5]))))
        incl = 2 * np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0, 1))
        ms = np.mean(incl ** 2)
        fast = np.linalg.norm(imu[ok, 1:4], axis=1) > 2.0
        accel = np.abs(np.linalg.norm(imu[ok, 4:7], axis=1) - 9.81) > 2.0
        k = max(1, int(round(1.0 / np.median(np.diff(imu[:, 0])))))
        avg = lambda v: np.convolve(v, np.ones(k) / k, mode='same')
        slow = np.mean(avg(2 * e[:, 1]) ** 2 + avg(2 * e[:, 2]) ** 2)
        n = len(incl)
        print(f"{trial[:34]:34s} {np.degrees(np.sqrt(ms)):5.2f} {np.sum(incl[fast] ** 2) / n / ms:10.2f}"
              f" {fast.mean():9.2f} {np.sum(incl[accel] ** 2) / n / ms:11.2f}"
              f" {np.degrees(np.sqrt(slow)):8.2f}")


if __name__ == '__main__':
    main()
