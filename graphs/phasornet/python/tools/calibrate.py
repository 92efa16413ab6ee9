"""Calibrates a stereo rig from chessboard pairs with OpenCV, and writes what `phasor rectify`
reads:

    .venv/bin/python graphs/phasornet/python/tools/calibrate.py 'DIR/left*.jpg' 'DIR/right*.jpg' \\
        --board 9x6 --square 25 --unit mm -o OUT

- The pairs are the two globs' files in name order, one left to one right. The board is given by
  its inner corners (columns x rows) and its square's side in `--unit`, the unit T comes out in.
- OpenCV does the work, as its stereo_calib sample does: `findChessboardCorners` and
  `cornerSubPix` on each view, `initCameraMatrix2D` with square pixels for the first guess (or
  `--guess intrinsics.yml`), then `stereoCalibrateExtended` with the sample's flags (one focal
  length for both cameras, the guess's aspect ratio kept, no tangential distortion, the rational
  model with k3 to k5 fixed). A pair whose
  board is not found in either view is named and left out.
- Writes OUT/intrinsics.yml (M1, D1, M2, D2, image_width, image_height) and OUT/extrinsics.yml
  (R, T) in OpenCV FileStorage YAML, each atomically, and prints the RMS reprojection error and
  each pair's error in both views.

Then:

    target/release/phasor rectify --calib OUT/intrinsics.yml --calib OUT/extrinsics.yml \\
        LEFT RIGHT -o L.png R.png --rectified-calib OUT/rectified.yml
    target/release/phasor infer L.png R.png -o D.pfm --calib OUT/rectified.yml --calib-unit mm \\
        --ply CLOUD.ply

A bad argument or an unusable set of images is one line naming it, with exit status 2.
"""

from __future__ import annotations

import argparse
import glob
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from phasornet.sizes import parse_size  # noqa: E402 (after the path it is found on)
from phasornet.training.files import atomic_write_bytes  # noqa: E402

# OpenCV's stereo_calib sample's flags: the intrinsics.yml it ships was made with them
FLAGS = (
    cv2.CALIB_FIX_ASPECT_RATIO
    | cv2.CALIB_ZERO_TANGENT_DIST
    | cv2.CALIB_USE_INTRINSIC_GUESS
    | cv2.CALIB_SAME_FOCAL_LENGTH
    | cv2.CALIB_RATIONAL_MODEL
    | cv2.CALIB_FIX_K3
    | cv2.CALIB_FIX_K4
    | cv2.CALIB_FIX_K5
)
CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-5)
# at least this many usable pairs: each board view fixes 6 pose numbers, and the rig's own
# (two cameras' focal length, principal points and distortion, R, T) need several views to be
# told apart from the poses
MIN_PAIRS = 3


class CalibrationError(Exception):
    """What the user gets, with exit status 2."""


def find_board(path: Path, board: tuple[int, int]):
    """The sub-pixel inner corners of `board` in the image at `path`, and its size; None for the
    corners where the board is not found."""
    gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise CalibrationError(f"{path}: not an image OpenCV can read")
    ok, corners = cv2.findChessboardCorners(gray, board)
    if not ok:
        return None, gray.shape[::-1]
    corners = cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), (3, 30, 0.01))
    return corners, gray.shape[::-1]


def say(line: str) -> None:
    print(line, file=sys.stderr)


def calibrate(lefts: list[Path], rights: list[Path], board, square: float, guess: Path | None):
    """OpenCV's stereo calibration of the pairs; returns the nodes of intrinsics.yml and
    extrinsics.yml, the RMS error, and per used pair its name and its two views' errors."""
    if len(lefts) != len(rights):
        raise CalibrationError(f"{len(lefts)} left images but {len(rights)} right ones: give one right per left")
    cols, rows = board
    grid = np.zeros((cols * rows, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square
    objects, left_points, right_points, used = [], [], [], []
    size = None
    for left, right in zip(lefts, rights, strict=True):
        (cl, sl), (cr, sr) = find_board(left, board), find_board(right, board)
        for path, s in ((left, sl), (right, sr)):
            if size is None:
                size = s
            elif s != size:
                raise CalibrationError(f"{path} is {s[0]}x{s[1]}, but {lefts[0]} is {size[0]}x{size[1]}")
        missing = [p.name for p, c in ((left, cl), (right, cr)) if c is None]
        if missing:
            say(f"calibrate: {' and '.join(missing)}: no {cols}x{rows} board found; pair left out")
            continue
        objects.append(grid)
        left_points.append(cl)
        right_points.append(cr)
        used.append((left.name, right.name))
    if len(used) < MIN_PAIRS:
        raise CalibrationError(
            f"the board was found in both views of {len(used)} pair(s); calibration needs at least {MIN_PAIRS}"
        )
    if guess is not None:
        fs = cv2.FileStorage(str(guess), cv2.FILE_STORAGE_READ)
        nodes = {n: fs.getNode(n).mat() for n in ("M1", "D1", "M2", "D2")}
        fs.release()
        if any(v is None for v in nodes.values()):
            raise CalibrationError(f"{guess}: needs M1, D1, M2 and D2")
        m1, d1, m2, d2 = nodes["M1"], nodes["D1"], nodes["M2"], nodes["D2"]
    else:
        m1 = cv2.initCameraMatrix2D(objects, left_points, size, 1.0)
        m2 = cv2.initCameraMatrix2D(objects, right_points, size, 1.0)
        d1 = d2 = np.zeros((1, 14))
    rms, m1, d1, m2, d2, r, t, _e, _f, _rvecs, _tvecs, per_view = cv2.stereoCalibrateExtended(
        objects,
        left_points,
        right_points,
        m1,
        d1,
        m2,
        d2,
        size,
        np.eye(3),
        np.zeros((3, 1)),
        flags=FLAGS,
        criteria=CRITERIA,
    )
    values = [rms, m1, d1, m2, d2, r, t]
    if not all(np.all(np.isfinite(v)) for v in values):
        raise CalibrationError("OpenCV's calibration did not converge (a value is not finite)")
    intrinsics = {"M1": m1, "D1": d1, "M2": m2, "D2": d2, "image_width": size[0], "image_height": size[1]}
    extrinsics = {"R": r, "T": t}
    errors = [(f"{a} + {b}", float(e[0]), float(e[1])) for (a, b), e in zip(used, per_view, strict=True)]
    return intrinsics, extrinsics, float(rms), errors


def storage_text(nodes: dict) -> bytes:
    """The nodes as OpenCV FileStorage YAML, made in memory so that the file is written whole."""
    fs = cv2.FileStorage(".yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    for name, value in nodes.items():
        fs.write(name, value)
    return fs.releaseAndGetString().encode()


def images(pattern: str, what: str) -> list[Path]:
    found = sorted(Path(p) for p in glob.glob(pattern) if Path(p).is_file())
    if not found:
        raise CalibrationError(f"{what} {pattern!r}: no such files")
    return found


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="calibrate.py", description=__doc__.split("\n\n")[0])
    p.add_argument("left", help="the left views, a glob such as 'DIR/left*.jpg' (quoted)")
    p.add_argument("right", help="the right views, a glob; paired with the left ones in name order")
    p.add_argument("--board", required=True, help="inner corners, columns x rows, such as 9x6")
    p.add_argument("--square", type=float, required=True, help="the side of a square, in --unit")
    p.add_argument("--unit", choices=["m", "cm", "mm"], required=True, help="the unit of --square, and of T")
    p.add_argument("--guess", type=Path, help="a first guess of M1, D1, M2, D2 (OpenCV YAML or XML)")
    p.add_argument("-o", "--out", type=Path, required=True, help="the folder for intrinsics.yml and extrinsics.yml")
    a = p.parse_args(argv)
    try:
        board = parse_size(a.board, least=(2, 2), most=(1000, 1000))
    except ValueError as e:
        p.error(f"--board {e}")
    if not (np.isfinite(a.square) and a.square > 0):
        p.error(f"--square {a.square}: must be a positive, finite length")
    try:
        if not a.out.is_dir():
            raise CalibrationError(f"-o {a.out}: no such folder")
        intrinsics, extrinsics, rms, errors = calibrate(
            images(a.left, "left"), images(a.right, "right"), board, a.square, a.guess
        )
        texts = {a.out / "intrinsics.yml": storage_text(intrinsics), a.out / "extrinsics.yml": storage_text(extrinsics)}
        for path, text in texts.items():
            atomic_write_bytes(path, text)
    except CalibrationError as e:
        print(f"calibrate: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"calibrate: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
        return 2
    print(f"calibrate: {len(errors)} pairs, RMS reprojection error {rms:.3f} px")
    for name, left, right in errors:
        print(f"  {name}: {left:.3f} px left, {right:.3f} px right")
    t = extrinsics["T"].ravel()
    print(f"baseline {np.linalg.norm(t):.4g} {a.unit}; wrote {', '.join(str(p) for p in texts)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
