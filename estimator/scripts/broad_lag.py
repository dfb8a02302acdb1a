#!/usr/bin/env python3
"""Timing of the gyro and of an estimate against BROAD's optical truth, in samples.

usage: broad_lag.py DATA_DIR EST_DIR
  EST_DIR as for broad_eval.py (<trial>.quat.csv, body -> NED).

Per trial, by cross-correlating body-frame angular rates (sub-sample, parabolic peak):
  gyro-vs-truth   how far the gyro samples lag the truth's rate at the sample instant
                  (central difference of the truth, q[k-1] -> q[k+1]);
  est-vs-truth    how far the estimate lags the truth (both rates by central difference);
  est-vs-gyro     how far the estimate lags the gyro (-0.5: the right-endpoint rule
                  q[k] = q[k-1] * exp(w[k] dt) refers the attitude half a sample after the
                  gyro's instant when the gyro is read as instantaneous; see ROBUST.md,
                  "Discretisation and output time").
Positive = lags."""
import glob, os, sys
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', '..', '..',
                                'shared', 'tools'))
sys.path.insert(0, '/work/shared/tools')
import broad_eval as be  # noqa: E402


def central_rate(q, dt):
    """Body-frame rate at each sample from q[k-1]^-1 q[k+1] (rows 0 and n-1 are NaN)."""
    q = be.normalize(q)
    d = be.normalize(be.qmul(be.qinv(q[:-2]), q[2:]))
    d *= np.sign(d[:, :1])
    s = np.linalg.norm(d[:, 1:], axis=1)
    angle = 2 * np.arcsin(np.clip(s, 0, 1))
    r = d[:, 1:] / np.maximum(s, 1e-12)[:, None] * (angle / (2 * dt))[:, None]
    nan = np.full((1, 3), np.nan)
    return np.vstack([nan, r, nan])


def lag(x, y, max_lag=8):
    """Lag of y behind x in samples (y[k] ~ x[k - L]), from the peak of their correlation."""
    ok = np.all(np.isfinite(x), 1) & np.all(np.isfinite(y), 1)
    idx = np.where(ok)[0]
    idx = idx[(idx >= max_lag) & (idx < len(x) - max_lag)]
    x, y = np.nan_to_num(x), np.nan_to_num(y)
    c = np.array([np.sum(y[idx] * x[idx - k]) for k in range(-max_lag, max_lag + 1)])
    i = int(np.argmax(c))
    frac = 0.0
    if 0 < i < len(c) - 1:
        frac = 0.5 * (c[i - 1] - c[i + 1]) / (c[i - 1] - 2 * c[i] + c[i + 1])
    return i - max_lag + frac


def main():
    data, est = sys.argv[1], sys.argv[2]
    print(f"{'trial':34s} {'gyro-vs-truth':>13s} {'est-vs-truth':>12s} {'est-vs-gyro':>11s}")
    for imu_path in sorted(glob.glob(f'{data}/*.imu.csv.gz')):
        trial = os.path.basename(imu_path).replace('.imu.csv.gz', '')
        est_path = f'{est}/{trial}.quat.csv'
        if not os.path.exists(est_path):
            continue
        _, imu = be.read_csv(imu_path)
        _, truth = be.read_csv(f'{data}/{trial}.truth.csv.gz')
        _, q = be.read_csv(est_path)
        dt = float(np.median(np.diff(imu[:, 0])))
        qt = truth[:, 1:5].copy()
        bad = ~np.all(np.isfinite(qt), axis=1)
        qt[bad] = [1.0, 0.0, 0.0, 0.0]
        w_truth = central_rate(qt, dt)
        bad_any = bad.copy()
        bad_any[1:] |= bad[:-1]
        bad_any[:-1] |= bad[1:]
        w_truth[bad_any] = np.nan
        w_est = central_rate(q[:, 1:5], dt)
        gyro = imu[:, 1:4]
        print(f"{trial[:34]:34s} {lag(w_truth, gyro):13.2f} {lag(w_truth, w_est):12.2f}"
              f" {lag(gyro, w_est):11.2f}")


if __name__ == '__main__':
    main()
