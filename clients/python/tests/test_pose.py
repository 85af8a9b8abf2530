"""The frame assembly of examples/mediapipe_pose.py, without mediapipe: MediaPipe's landmark
objects are plain objects with x, y, z (and visibility) attributes."""

from types import SimpleNamespace

import numpy as np
import pytest

from articulate_client import N_POSE_LANDMARKS, N_POSE_VALUES, pose_frame


def landmarks(n=N_POSE_LANDMARKS):
    return [SimpleNamespace(x=i + 0.25, y=-i - 0.5, z=10.0 * i, visibility=0.9) for i in range(n)]


def test_99_values_landmark_by_landmark_x_y_z():
    v = pose_frame(landmarks())
    assert N_POSE_VALUES == 99 and v.shape == (99,) and v.dtype == np.float32
    for i in range(N_POSE_LANDMARKS):
        assert list(v[3 * i:3 * i + 3]) == [i + 0.25, -i - 0.5, 10.0 * i]


def test_a_results_message_a_list_and_an_array_give_the_same_frame():
    lms = landmarks()
    message = SimpleNamespace(landmark=lms)  # results.pose_world_landmarks
    array = np.array([[l.x, l.y, l.z, l.visibility] for l in lms])  # visibility column dropped
    rows = [(l.x, l.y, l.z) for l in lms]
    for other in (message, array, rows):
        assert np.array_equal(pose_frame(other), pose_frame(lms))


def test_no_person_gives_no_frame_and_a_wrong_count_is_an_error():
    assert pose_frame(None) is None
    for n in (0, 32, 34):
        with pytest.raises(ValueError, match="expected 33 landmarks"):
            pose_frame(landmarks(n))
    with pytest.raises(ValueError, match="expected 33 landmarks"):
        pose_frame(np.zeros((33, 2)))
