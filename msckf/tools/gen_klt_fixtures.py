#!/usr/bin/env python3
"""Write the OpenCV reference fixtures for the msckf crate's KLT tests.

Run once from the repository root (needs opencv-python-headless and numpy):

    python3 msckf/tools/gen_klt_fixtures.py
    python3 msckf/tools/gen_klt_fixtures.py \
        --base msckf/tests/data/euroc/cam1/1403715273262142976.png --out msckf/tests/data/klt_cam1

The second set (the right camera's image of the same instant, a second, independent scene for
the tracker) checks that what was tuned on the first generalises. `--flip 0|1|-1` mirrors the
source frame (vertically, horizontally, both) for further hold-out sets.

The previous image is the central 640x400 crop of a real EuRoC frame (`klt/prev.png`). The next
image of each case is the same crop of the whole frame warped by a known transform (shifts,
rotations, affine maps, homographies, some with a brightness and contrast change) with
cv2.warpPerspective (bilinear), so new scene content enters at the borders as it does when a
camera moves; only where the warp reaches beyond the whole frame is it black. For each case it
writes the warped image `klt/<case>.png` and `klt/<case>.csv` with one row per corner of the
previous image (cv2.goodFeaturesToTrack, at most 300 corners):

    x,y,gt_x,gt_y,guess_x,guess_y,guess_a11,guess_a12,guess_a21,guess_a22,cv_x,cv_y,cv_status,cvg_x,cvg_y,cvg_status

`gt` is the exact image of the corner under the warp. `guess` is what a gyro predicts: the
image of the corner under the rotational part of the warp (the in-plane rotation of the
`rotate_*` cases, the whole K R K^-1 of the `homography_*` cases, nothing for shifts and affine
maps, which a gyro cannot see), and `guess_a..` the local Jacobian of that prediction at the
corner (row-major 2x2). `cv` is cv2.calcOpticalFlowPyrLK's result with a 21x21 window
and maxLevel 3 (levels 0-3), its default termination criteria (30 iterations, 0.01 px) and
default minEigThreshold, starting from the corner itself (no initial guess); `cvg` is the same
started from `guess` (OPTFLOW_USE_INITIAL_FLOW).
"""
import argparse
import math
import pathlib

import cv2
import numpy as np

DATA = pathlib.Path(__file__).resolve().parent.parent / "tests" / "data"
BASE = DATA / "euroc/cam0/1403715273262142976.png"
# EuRoC cam0 intrinsics in crop coordinates, for homographies of a rotating camera H = K R K^-1.
K = np.array([[458.654, 0.0, 367.215 - 56], [0.0, 457.296, 248.375 - 40], [0.0, 0.0, 1.0]])


# Crop of the whole 752x480 frame used as the image, origin (x, y) and size (w, h).
CROP = (56, 40, 640, 400)


def rotation_about_centre(deg, scale, shift, size):
    w, h = size
    m = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), deg, scale)
    m[:, 2] += shift
    return np.vstack([m, [0.0, 0.0, 1.0]])


def camera_rotation(yaw_deg, pitch_deg, roll_deg):
    r, _ = cv2.Rodrigues(np.radians([pitch_deg, yaw_deg, roll_deg]))
    return K @ r @ np.linalg.inv(K)


def cases(size):
    # name: (3x3 forward map, 3x3 gyro prediction, brightness gain, brightness offset)
    eye = np.eye(3)
    rot5 = rotation_about_centre(5.0, 1.0, (0.0, 0.0), size)
    rot15 = rotation_about_centre(15.0, 1.0, (0.0, 0.0), size)
    rot8 = rotation_about_centre(8.0, 1.0, (0.0, 0.0), size)
    mild = camera_rotation(2.0, 1.0, 0.5)
    strong = camera_rotation(4.0, -3.0, 6.0)
    return {
        "shift_small": (np.array([[1, 0, 2.3], [0, 1, -1.7], [0, 0, 1.0]]), eye, 1.0, 0.0),
        "shift_large": (np.array([[1, 0, 17.6], [0, 1, 11.2], [0, 0, 1.0]]), eye, 1.0, 0.0),
        "rotate_5": (rotation_about_centre(5.0, 1.0, (3.0, 2.0), size), rot5, 1.0, 0.0),
        "rotate_15": (rot15, rot15, 1.0, 0.0),
        "affine": (np.array([[1.06, 0.04, -12.0], [-0.03, 0.97, 9.0], [0, 0, 1.0]]), eye, 1.0, 0.0),
        "homography_mild": (mild, mild, 1.0, 0.0),
        "homography_strong": (strong, strong, 1.0, 0.0),
        "shift_brightness": (np.array([[1, 0, 4.4], [0, 1, 3.1], [0, 0, 1.0]]), eye, 1.3, -25.0),
        "rotate_brightness": (rot8, rot8, 0.7, 30.0),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", type=pathlib.Path, default=BASE, help="source 752x480 frame")
    ap.add_argument("--out", type=pathlib.Path, default=DATA / "klt", help="output folder")
    ap.add_argument("--flip", type=int, choices=[0, 1, -1], help="mirror the source (cv2.flip)")
    args = ap.parse_args()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    full = cv2.imread(str(args.base), cv2.IMREAD_UNCHANGED)
    assert full is not None and full.dtype == np.uint8 and full.ndim == 2
    if args.flip is not None:
        full = np.ascontiguousarray(cv2.flip(full, args.flip))
    ox, oy, w, h = CROP
    prev = np.ascontiguousarray(full[oy : oy + h, ox : ox + w])
    cv2.imwrite(str(out / "prev.png"), prev, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    # Crop coordinates x = X - o; the next crop is next(x') = prev(M^-1 x') = full(T_o M^-1 x'),
    # i.e. full warped by M T_o^-1.
    t_o_inv = np.array([[1.0, 0.0, -ox], [0.0, 1.0, -oy], [0.0, 0.0, 1.0]])
    corners = cv2.goodFeaturesToTrack(prev, maxCorners=300, qualityLevel=0.01, minDistance=8)
    pts = corners.reshape(-1, 2).astype(np.float32)
    for name, (m, pred, gain, offset) in cases((w, h)).items():
        nxt = cv2.warpPerspective(full, m @ t_o_inv, (w, h), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if gain != 1.0 or offset != 0.0:
            nxt = np.clip(np.rint(nxt.astype(np.float64) * gain + offset), 0, 255).astype(np.uint8)
        gt = cv2.perspectiveTransform(pts.reshape(-1, 1, 2).astype(np.float64), m).reshape(-1, 2)
        cv_pts, status, _ = cv2.calcOpticalFlowPyrLK(
            prev, nxt, pts.reshape(-1, 1, 2), None, winSize=(21, 21), maxLevel=3)
        cv_pts = cv_pts.reshape(-1, 2)
        status = status.reshape(-1)
        guess = cv2.perspectiveTransform(pts.reshape(-1, 1, 2).astype(np.float64), pred)
        guess = guess.reshape(-1, 2).astype(np.float32)
        cvg, statusg, _ = cv2.calcOpticalFlowPyrLK(
            prev, nxt, pts.reshape(-1, 1, 2), guess.reshape(-1, 1, 2).copy(), winSize=(21, 21),
            maxLevel=3, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        cvg = cvg.reshape(-1, 2)
        jac = []
        for x, y in pts.astype(np.float64):
            probe = np.array([[x + 0.5, y], [x - 0.5, y], [x, y + 0.5], [x, y - 0.5]])
            q = cv2.perspectiveTransform(probe.reshape(-1, 1, 2), pred).reshape(-1, 2)
            dx, dy = q[0] - q[1], q[2] - q[3]
            jac.append((dx[0], dy[0], dx[1], dy[1]))
        statusg = statusg.reshape(-1)
        cv2.imwrite(str(out / f"{name}.png"), nxt, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        with (out / f"{name}.csv").open("w") as f:
            f.write("x,y,gt_x,gt_y,guess_x,guess_y,guess_a11,guess_a12,guess_a21,guess_a22,cv_x,cv_y,cv_status,cvg_x,cvg_y,cvg_status\n")
            for p, g, q, a, c, s, cg, sg in zip(pts, gt, guess, jac, cv_pts, status, cvg, statusg):
                f.write(f"{p[0]:.6f},{p[1]:.6f},{g[0]:.6f},{g[1]:.6f},{q[0]:.6f},{q[1]:.6f},"
                        f"{a[0]:.8f},{a[1]:.8f},{a[2]:.8f},{a[3]:.8f},"
                        f"{c[0]:.6f},{c[1]:.6f},{int(s)},{cg[0]:.6f},{cg[1]:.6f},{int(sg)}\n")
        inside = (gt[:, 0] >= 0) & (gt[:, 1] >= 0) & (gt[:, 0] <= w - 1) & (gt[:, 1] <= h - 1)
        err = np.hypot(*(cv_pts - gt).T)
        ok = status == 1
        correct = ok & inside & (err < 1.0)
        print(f"{name}: {len(pts)} corners, {inside.sum()} stay in view; OpenCV tracked {ok.sum()}, "
              f"correct {correct.sum()}, wrong {(ok & ~correct).sum()}, "
              f"median error {np.median(err[ok]):.4f} px; with the guess correct "
              f"{(statusg.astype(bool) & inside & (np.hypot(*(cvg - gt).T) < 1.0)).sum()}")


if __name__ == "__main__":
    main()
