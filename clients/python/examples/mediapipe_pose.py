#!/usr/bin/env python3
"""Webcam -> MediaPipe Pose -> articulate frames: 33 world landmarks x (x, y, z) = 99 values.

Needs a camera and two packages this client does not install:

    pip install mediapipe opencv-python
    python mediapipe_pose.py --camera 0

Run the daemon with `[keywords] frame_rate_hz` set to the camera's rate (often 30). Each image
with a person becomes one frame (`articulate_client.pose_frame`: landmark 0's x y z, then
landmark 1's, ...); an image without one sends nothing. Not run by the tests (no camera
there); `pose_frame` is, in tests/test_pose.py.
"""

import argparse
import signal
import sys

from articulate_client import FRAMES_SERVICE, FramePublisher, pose_frame


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--camera", type=int, default=0, help="OpenCV camera index (0)")
    p.add_argument("--stream", type=int, default=0, help="stream id (0)")
    p.add_argument("--service", default=FRAMES_SERVICE, help=f"frames service ({FRAMES_SERVICE})")
    args = p.parse_args()
    try:
        import cv2
        import mediapipe as mp
    except ImportError as e:
        print(f"error: {e.name} is not installed (pip install mediapipe opencv-python)",
              file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))

    camera = cv2.VideoCapture(args.camera)
    if not camera.isOpened():
        print(f"error: cannot open camera {args.camera}", file=sys.stderr)
        return 2
    sent = 0
    with FramePublisher(args.stream, args.service) as pub, \
            mp.solutions.pose.Pose(model_complexity=1) as pose:
        try:
            while True:
                ok, image = camera.read()
                if not ok:
                    break
                results = pose.process(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
                values = pose_frame(results.pose_world_landmarks)
                if values is None:
                    continue
                sent += pub.send(values) > 0
        except KeyboardInterrupt:
            pass
    camera.release()
    print(f"sent {sent} frames", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
