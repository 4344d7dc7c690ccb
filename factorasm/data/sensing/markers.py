"""Square fiducial markers: detection and pose estimation with OpenCV's ArUco module, and
rendering of camera frames that show markers at known poses (for tests and simulation).

Detection uses ``cv2.aruco.ArucoDetector`` (Garrido-Jurado et al., "Automatic generation and
detection of highly reliable fiducial markers under occlusion", Pattern Recognit. 2014); each
marker's pose ``T_camera_marker`` comes from its four corners by ``cv2.solvePnP`` with
``SOLVEPNP_IPPE_SQUARE`` after sub-pixel corner refinement (Collins & Bartoli, "Infinitesimal plane-based pose estimation",
IJCV 2014). The marker frame has its origin at the square's centre, x to the right, y up and z
out of the printed face, and ``marker_length_m`` is the side of the black square. Camera frames
follow OpenCV: x right, y down, z forward.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from factorasm.errors import PoseInputError

Array = NDArray[np.float64]
DICTIONARIES = ("DICT_4X4_50", "DICT_5X5_100", "DICT_6X6_250", "DICT_ARUCO_ORIGINAL")


def _dictionary(name: str) -> cv2.aruco.Dictionary:
    if name not in DICTIONARIES:
        raise PoseInputError(f"unknown marker dictionary {name!r}; choose one of {', '.join(DICTIONARIES)}")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def _corners(marker_length_m: float) -> Array:
    """(4, 3) corners in the marker frame, in ArUco's order: top-left, top-right, bottom-right,
    bottom-left (seen from the front)."""
    h = marker_length_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def _detect(image: NDArray[np.uint8], dictionary: str) -> dict[int, Array]:
    """``{marker id: (4, 2) corner pixels}`` found in a grey or BGR image (sub-pixel refined)."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    corners, ids, _ = cv2.aruco.ArucoDetector(_dictionary(dictionary), parameters).detectMarkers(grey)
    if ids is None:
        return {}
    return {int(m): c.reshape(4, 2).astype(np.float64) for c, m in zip(corners, ids.ravel())}


def _solve(object_points: Array, image_points: Array, camera_matrix: Array, dist_coeffs: Array | None, flags: int) -> Array | None:
    distortion = np.zeros(5) if dist_coeffs is None else np.asarray(dist_coeffs, dtype=np.float64)
    found, rvec, tvec = cv2.solvePnP(object_points, image_points, np.asarray(camera_matrix, dtype=np.float64),
                                     distortion, flags=flags)
    if not found:
        return None
    pose = np.eye(4)
    pose[:3, :3] = cv2.Rodrigues(rvec)[0]
    pose[:3, 3] = tvec.ravel()
    return pose


class BundlePose(NamedTuple):
    """A part's ``T_camera_part`` (4, 4) and the ids of the markers it was fitted to."""

    pose: Array
    markers: tuple[int, ...]


def detect_bundle_poses(
    image: NDArray[np.uint8], camera_matrix: Array, dist_coeffs: Array | None, marker_length_m: float,
    bundles: Mapping[str, Mapping[int, Array]], dictionary: str = "DICT_4X4_50",
) -> dict[str, BundlePose]:
    """``{part: BundlePose}`` from all the corners of each part's detected markers at once
    (``bundles[part][id] = T_part_marker``), by ``cv2.solvePnP`` with ``SOLVEPNP_SQPNP``
    (Terzakis & Lourakis, ECCV 2020): several markers spread over a part fix its pose far
    better than one, and avoid the two-fold ambiguity of a single small square."""
    found = _detect(image, dictionary)
    corners = _corners(marker_length_m)
    poses = {}
    for part, bundle in bundles.items():
        seen = [m for m in bundle if m in found]
        if len(seen) == 1:  # one square: its own solver, then T_camera_part = T_camera_marker T_part_marker^-1
            pose = _solve(corners, found[seen[0]], camera_matrix, dist_coeffs, cv2.SOLVEPNP_IPPE_SQUARE)
            pose = None if pose is None else pose @ np.linalg.inv(bundle[seen[0]])
        elif seen:
            object_points = np.concatenate([corners @ bundle[m][:3, :3].T + bundle[m][:3, 3] for m in seen])
            pose = _solve(object_points, np.concatenate([found[m] for m in seen]), camera_matrix, dist_coeffs,
                          cv2.SOLVEPNP_SQPNP)
        else:
            pose = None
        if pose is not None:
            poses[part] = BundlePose(pose, tuple(seen))
    return poses


def detect_marker_poses(
    image: NDArray[np.uint8], camera_matrix: Array, dist_coeffs: Array | None, marker_length_m: float,
    dictionary: str = "DICT_4X4_50",
) -> dict[int, Array]:
    """``{marker id: T_camera_marker}`` (4, 4) for every marker found in a grey or BGR image,
    each from its own four corners (``SOLVEPNP_IPPE_SQUARE``)."""
    poses = {}
    for marker, corners in _detect(image, dictionary).items():
        pose = _solve(_corners(marker_length_m), corners, camera_matrix, dist_coeffs, cv2.SOLVEPNP_IPPE_SQUARE)
        if pose is not None:
            poses[marker] = pose
    return poses


def render_markers(
    poses: Mapping[int, Array], camera_matrix: Array, size: tuple[int, int], marker_length_m: float,
    dictionary: str = "DICT_4X4_50", pixels_per_marker: int = 400, background: int = 200,
) -> NDArray[np.uint8]:
    """A grey (height, width) = ``size`` frame of a pinhole camera (no distortion) showing each
    marker ``id`` at ``T_camera_marker = poses[id]``: the real ArUco bitmap with a white quiet
    zone of one marker cell, warped by the plane's homography ``K [r1 r2 t]``. Markers are
    drawn far to near; ones behind the camera are skipped."""
    height, width = size
    frame = np.full((height, width), background, dtype=np.uint8)
    bits = _dictionary(dictionary).markerSize + 2  # cells across the black square, border included
    margin = pixels_per_marker // bits
    k = np.asarray(camera_matrix, dtype=np.float64)
    for marker, pose in sorted(poses.items(), key=lambda item: -item[1][2, 3]):
        if pose[2, 3] <= 0:
            continue
        bitmap = cv2.aruco.generateImageMarker(_dictionary(dictionary), int(marker), pixels_per_marker)
        padded = cv2.copyMakeBorder(bitmap, margin, margin, margin, margin, cv2.BORDER_CONSTANT, value=255)
        side = padded.shape[0]
        metres_per_pixel = marker_length_m / pixels_per_marker
        # (u, v, 1) in the padded bitmap -> (x, y, 1) on the marker plane (y up, origin at the centre)
        to_plane = np.array([[metres_per_pixel, 0.0, -metres_per_pixel * side / 2.0],
                             [0.0, -metres_per_pixel, metres_per_pixel * side / 2.0], [0.0, 0.0, 1.0]])
        homography = k @ np.column_stack([pose[:3, 0], pose[:3, 1], pose[:3, 3]]) @ to_plane
        warped = cv2.warpPerspective(padded, homography, (width, height), flags=cv2.INTER_LINEAR)
        mask = cv2.warpPerspective(np.full_like(padded, 255), homography, (width, height), flags=cv2.INTER_LINEAR)
        alpha = mask.astype(np.float64) / 255.0
        frame = (alpha * warped + (1.0 - alpha) * frame).round().astype(np.uint8)
    return frame
