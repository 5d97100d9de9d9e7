#!/usr/bin/env python3
"""Write the OpenCV reference fixtures for the msckf crate's FAST and pyramid tests.

Run once from the repository root (needs opencv-python-headless and numpy):

    /work/venv-cv/bin/python msckf/tools/gen_fast_fixtures.py

For every test image, threshold and suppression mode it runs OpenCV's FastFeatureDetector
(TYPE_9_16) and writes the corners as CSV `x,y,score` (score = KeyPoint.response, which OpenCV
only computes when suppression is on; it writes 0 otherwise). It also writes cv2.pyrDown levels of
two crops of a EuRoC frame (even and odd sizes) as PNG, and cv2.projectPoints /
cv2.fisheye.projectPoints of random 3-D points through the EuRoC cam0 calibration and a fisheye
calibration (the camera-model tests' independent reference).
"""
import pathlib

import cv2
import numpy as np

DATA = pathlib.Path(__file__).resolve().parent.parent / "tests" / "data"
IMAGES = {
    "euroc_cam0_1403715273262142976": DATA / "euroc/cam0/1403715273262142976.png",
    "euroc_cam1_1403715273262142976": DATA / "euroc/cam1/1403715273262142976.png",
    "euroc_cam0_1403715276262142976": DATA / "euroc/cam0/1403715276262142976.png",
    "camera": DATA / "other/camera.png",
    "coins": DATA / "other/coins.png",
}
# (threshold, nonmax suppression): msckf_vio's 10 with suppression, and 20 and 40 both ways.
MODES = [(10, True), (20, True), (20, False), (40, True), (40, False)]


def fast_fixtures():
    out = DATA / "fast"
    out.mkdir(exist_ok=True)
    for name, path in IMAGES.items():
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        assert img is not None and img.dtype == np.uint8 and img.ndim == 2, path
        for threshold, nms in MODES:
            det = cv2.FastFeatureDetector_create(
                threshold=threshold,
                nonmaxSuppression=nms,
                type=cv2.FastFeatureDetector_TYPE_9_16,
            )
            kps = det.detect(img)
            rows = sorted((int(round(k.pt[0])), int(round(k.pt[1])), int(k.response)) for k in kps)
            mode = "nms" if nms else "raw"
            csv = out / f"{name}_t{threshold}_{mode}.csv"
            with csv.open("w") as f:
                f.write("x,y,score\n")
                for x, y, s in rows:
                    f.write(f"{x},{y},{s}\n")
            print(f"{csv.name}: {len(rows)} corners")


def pyramid_fixtures():
    out = DATA / "pyramid"
    out.mkdir(exist_ok=True)
    img = cv2.imread(str(IMAGES["euroc_cam0_1403715273262142976"]), cv2.IMREAD_UNCHANGED)
    for name, (x, y, w, h) in {"even": (200, 120, 96, 64), "odd": (301, 207, 101, 77)}.items():
        level = np.ascontiguousarray(img[y : y + h, x : x + w])
        cv2.imwrite(str(out / f"{name}_0.png"), level)
        for l in range(1, 4):
            level = cv2.pyrDown(level)
            cv2.imwrite(str(out / f"{name}_{l}.png"), level)
        print(f"pyramid {name}: {w}x{h}, 4 levels")


# EuRoC cam0 (radial-tangential) and the TUM-VI cam0 fisheye calibration (equidistant).
RADTAN = dict(k=[458.654, 457.296, 367.215, 248.375],
              d=[-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05])
EQUIDISTANT = dict(k=[190.978477, 190.973307, 254.931706, 256.897442],
                   d=[0.0034823894022493434, 0.0007150348452162257,
                      -0.0020532361418706202, 0.00020293673591811182])


def camera_fixtures():
    out = DATA / "camera"
    out.mkdir(exist_ok=True)
    rng = np.random.default_rng(6)
    # Points in a 1-10 m deep frustum, inside roughly +-40 deg (radtan) and +-70 deg (fisheye).
    rows = []
    for model, cal, half in [("radtan", RADTAN, 0.75), ("equidistant", EQUIDISTANT, 2.5)]:
        z = rng.uniform(1.0, 10.0, 200)
        xy = rng.uniform(-half, half, (200, 2)) * z[:, None]
        pts = np.column_stack([xy, z]).astype(np.float64)
        fx, fy, cx, cy = cal["k"]
        kmat = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
        zero = np.zeros(3)
        if model == "radtan":
            uv, _ = cv2.projectPoints(pts, zero, zero, kmat, np.array(cal["d"], dtype=np.float64))
        else:
            uv, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), zero, zero, kmat,
                                              np.array(cal["d"], dtype=np.float64))
        for p, q in zip(pts, uv.reshape(-1, 2)):
            rows.append((model, *p, *q))
    with (out / "opencv_projections.csv").open("w") as f:
        f.write("model,X,Y,Z,u,v\n")
        for r in rows:
            f.write("%s,%.17g,%.17g,%.17g,%.17g,%.17g\n" % r)
    print(f"camera: {len(rows)} projections")


if __name__ == "__main__":
    print("OpenCV", cv2.__version__)
    fast_fixtures()
    pyramid_fixtures()
    camera_fixtures()
