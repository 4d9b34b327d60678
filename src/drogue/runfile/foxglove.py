"""Foxglove's well-known schemas as JSON Schema, and the builders of their messages (camera
calibration, compressed images): what makes a run file open in Foxglove as a film with its tracks."""

from __future__ import annotations

import base64
import datetime as dt
from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np

from drogue.camera import Camera
from drogue.errors import DrogueError
from drogue.timebase import PA1_TEST_DATE, foxglove_time

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
}
_POINT2 = {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}}}
_COLOR = {
    "type": "object",
    "properties": {k: {"type": "number", "minimum": 0, "maximum": 1} for k in ("r", "g", "b", "a")},
}

#: Foxglove's well-known schemas, as JSON Schema (field names as Foxglove defines them).
FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.CameraCalibration": {
        "title": "foxglove.CameraCalibration",
        "description": "Camera calibration parameters",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "width": {"type": "integer"},
            "height": {"type": "integer"},
            "distortion_model": {"type": "string"},
            "D": {"type": "array", "items": {"type": "number"}},
            "K": {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9},
            "R": {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9},
            "P": {"type": "array", "items": {"type": "number"}, "minItems": 12, "maxItems": 12},
        },
    },
    "foxglove.CompressedImage": {
        "title": "foxglove.CompressedImage",
        "description": "A compressed image",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "data": {"type": "string", "contentEncoding": "base64"},
            "format": {"type": "string"},
        },
    },
    "foxglove.ImageAnnotations": {
        "title": "foxglove.ImageAnnotations",
        "description": "Array of annotations for a 2D image",
        "type": "object",
        "properties": {
            "circles": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "timestamp": _TIME,
                        "position": _POINT2,
                        "diameter": {"type": "number"},
                        "thickness": {"type": "number"},
                        "fill_color": _COLOR,
                        "outline_color": _COLOR,
                    },
                },
            },
            "points": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "timestamp": _TIME,
                        "type": {"type": "integer", "description": "0 unknown, 1 points, 2 line loop, 3 line strip, 4 line list"},
                        "points": {"type": "array", "items": _POINT2},
                        "outline_color": _COLOR,
                        "outline_colors": {"type": "array", "items": _COLOR},
                        "fill_color": _COLOR,
                        "thickness": {"type": "number"},
                    },
                },
            },
            "texts": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "timestamp": _TIME,
                        "position": _POINT2,
                        "text": {"type": "string"},
                        "font_size": {"type": "number"},
                        "text_color": _COLOR,
                        "background_color": _COLOR,
                    },
                },
            },
        },
    },
}


def camera_calibration_message(camera: Camera, bet_s: float, frame_id: str = "camera", test_date: dt.date = PA1_TEST_DATE) -> dict[str, Any]:
    """A ``foxglove.CameraCalibration`` message for the camera (plumb_bob, P = [K | 0])."""
    K = camera.K
    return {
        "timestamp": foxglove_time(bet_s, test_date),
        "frame_id": frame_id,
        "width": camera.width_px,
        "height": camera.height_px,
        "distortion_model": "plumb_bob",
        "D": [float(v) for v in camera.D],
        "K": [float(v) for v in K.ravel()],
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [float(v) for v in np.hstack([K, np.zeros((3, 1))]).ravel()],
    }


def camera_from_calibration_message(message: dict[str, Any], name: str = "from the run file") -> Camera:
    """The camera model a ``foxglove.CameraCalibration`` message describes (K and plumb_bob D): the
    inverse of :func:`camera_calibration_message`."""
    K, D = message["K"], (list(message["D"]) + [0.0] * 5)[:5]
    return Camera(
        width_px=int(message["width"]),
        height_px=int(message["height"]),
        fx_px=K[0],
        fy_px=K[4],
        cx_px=K[2],
        cy_px=K[5],
        k1=D[0],
        k2=D[1],
        p1=D[2],
        p2=D[3],
        k3=D[4],
        name=name,
    )


def compressed_image_message(
    image: np.ndarray, bet_s: float, frame_id: str = "camera", quality: int = 85, test_date: dt.date = PA1_TEST_DATE
) -> dict[str, Any]:
    """A ``foxglove.CompressedImage`` (JPEG) message of a frame (BGR or grey uint8)."""
    ok, buffer = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise DrogueError(f"cannot JPEG-encode a frame of shape {image.shape} for the run file")
    return {
        "timestamp": foxglove_time(bet_s, test_date),
        "frame_id": frame_id,
        "data": base64.b64encode(buffer.tobytes()).decode("ascii"),
        "format": "jpeg",
    }


def decode_compressed_image(message: Mapping[str, Any]) -> np.ndarray:
    """Decode a ``foxglove.CompressedImage`` message back to a BGR uint8 array."""
    raw = np.frombuffer(base64.b64decode(message["data"]), dtype=np.uint8)
    image = cv2.imdecode(raw, cv2.IMREAD_COLOR)
    if image is None:
        raise DrogueError(f"image message at {message.get('timestamp')} cannot be decoded")
    return image
