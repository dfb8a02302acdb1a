#!/usr/bin/env python3
"""VQF (PyPI `vqf`, 9-D, default parameters) on the simulated flights written by the
`flights_csv` example: RMS error per Euler angle (ZYX roll, pitch, yaw; degrees) after the
settling time, mean +- std over seeds, as one more column of an `estimator flights` table.

usage: estimator flights ... | sed ... | vqf_flights.py DIR DECLINATION_RAD SETTLE_S SCENARIO
  reads the table of `estimator flights` (rows flight x angle, from its header line on) on
  stdin and prints it with VQF's column appended.

VQF's earth frame is ENU with north = magnetic north; its quaternion is turned into NED (as
broad_eval.py does) and then rotated about the vertical by the site's declination, since the
flights are scored against true heading (the project's filters are told the declination too).
VQF runs causally (its online update, not the offline smoother)."""
import glob, os, sys
import numpy as np
import vqf

S = np.sqrt(0.5)
Q_ENU_FROM_NED = np.array([0.0, S, S, 0.0])


def qmul(a, b):
    w1, x1, y1, z1 = np.moveaxis(np.atleast_2d(a), -1, 0)
    w2, x2, y2, z2 = np.moveaxis(np.atleast_2d(b), -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def euler_zyx(q):
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=1)


def vqf_rms(d, decl, settle_s):
    """{scenario: {flight: array (seeds, 3)}} of VQF's RMS errors, degrees."""
    q_decl = np.array([np.cos(decl / 2), 0.0, 0.0, np.sin(decl / 2)])
    q_ned_from_enu = Q_ENU_FROM_NED * np.array([1.0, -1, -1, -1])
    runs = {}
    for imu_path in sorted(glob.glob(f'{d}/*.imu.csv')):
        stem = imu_path[:-len('.imu.csv')]
        scenario, flight, seed = os.path.basename(stem).split('__')
        imu = np.loadtxt(imu_path, delimiter=',', skiprows=1, ndmin=2)
        truth = np.loadtxt(f'{stem}.truth.csv', delimiter=',', skiprows=1, ndmin=2)
        ts = float(np.median(np.diff(imu[:, 0])))
        out = vqf.VQF(ts).updateBatch(np.ascontiguousarray(imu[:, 1:4]),
                                      np.ascontiguousarray(imu[:, 4:7]),
                                      np.ascontiguousarray(imu[:, 7:10]))['quat9D']
        q = qmul(q_decl, qmul(q_ned_from_enu, out))
        err = np.degrees(euler_zyx(q) - euler_zyx(truth[:, 1:5]))
        err = (err + 180.0) % 360.0 - 180.0
        keep = truth[:, 0] >= settle_s
        rms = np.sqrt(np.mean(err[keep] ** 2, axis=0))
        runs.setdefault(scenario, {}).setdefault(flight, []).append(rms)
    return {s: {f: np.array(v) for f, v in fl.items()} for s, fl in runs.items()}


def main():
    d, decl, settle_s, scenario = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
    runs = vqf_rms(d, decl, settle_s)[scenario]
    flight = None
    angle = 0
    for line in sys.stdin.read().splitlines():
        if line.startswith('flight'):
            print(f"{line}{'vqf':>16}")
            continue
        if line and not line[0].isspace():
            flight = line.split()[0]
            angle = 0
        r = runs.get(flight)
        if r is None or not line.strip():
            print(line)
            continue
        mean = r[:, angle].mean()
        std = r[:, angle].std(ddof=1) if len(r) > 1 else 0.0
        print(f"{line}{mean:>11.2f} ± {std:.2f}")
        angle += 1


if __name__ == '__main__':
    main()
