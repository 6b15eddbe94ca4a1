"""The camera as an operator source: a person's pose landmarks from MediaPipe (mediapipe_pose), on
a webcam live (webcam) or a video, as files (landmark_frames), smoothed (landmark_filter), mapped
onto the 23-segment body (pose_landmarks) and played to the loop as the human-frame signal
(camera_operator). docs/operators.md, "Camera"."""
