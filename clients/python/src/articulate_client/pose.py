"""Frames from a pose estimator: MediaPipe Pose's 33 world landmarks, x y z each.

`pose_frame` is the whole of the assembly `examples/mediapipe_pose.py` does, kept here (and
tested) so the example needs nothing but a camera and `mediapipe` to add.
"""

from typing import Any, Optional

import numpy as np

#: Landmarks of MediaPipe Pose (BlazePose): nose, eyes, ears, mouth, shoulders ... feet.
N_POSE_LANDMARKS = 33
#: Values per frame: x, y, z of every landmark, landmark by landmark.
N_POSE_VALUES = 3 * N_POSE_LANDMARKS


def pose_frame(landmarks: Any) -> Optional[np.ndarray]:
    """The 99 values of one frame: x, y, z of landmark 0, then of landmark 1, ... 32.

    `landmarks` is what MediaPipe returns for one image: `results.pose_world_landmarks` (a
    message with a `.landmark` list), its `.landmark` list itself (objects with `.x .y .z`),
    or an array of 33 rows whose first three columns are x, y, z (visibility and presence
    columns are ignored). None (no person in the image) gives None: send no frame then, and
    the stream goes on with a gap. Raises ValueError for another number of landmarks.
    """
    if landmarks is None:
        return None
    if hasattr(landmarks, "landmark"):
        landmarks = landmarks.landmark
    if isinstance(landmarks, np.ndarray):
        rows = landmarks
    else:
        rows = [
            (lm.x, lm.y, lm.z) if hasattr(lm, "x") else tuple(lm)[:3] for lm in landmarks
        ]
    xyz = np.asarray(rows, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[0] != N_POSE_LANDMARKS or xyz.shape[1] < 3:
        raise ValueError(
            f"expected {N_POSE_LANDMARKS} landmarks of x, y, z, got an array of shape {xyz.shape}"
        )
    return np.ascontiguousarray(xyz[:, :3], dtype=np.float32).reshape(N_POSE_VALUES)
