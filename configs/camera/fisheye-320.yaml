# A 320x240 downward equidistant fisheye: ~197 deg across the width, ~150 deg across the height
# (theta = r / f with f = 92 px, plus small cv2.fisheye k1..k4 terms). Rays in the corners point above the
# horizon: the renderer draws them as sky.
# OpenCV conventions (docs/camera.md): K row-major in pixels, distortion = cv2.fisheye (k1 k2 k3 k4).
# Mounting: looking straight down, image up = body forward.
name: fisheye-320
model: fisheye
image_width: 320
image_height: 240
camera_matrix: [92.0, 0.0, 159.5, 0.0, 92.0, 119.5, 0.0, 0.0, 1.0]
distortion_coefficients: [0.01, -0.002, 0.0, 0.0]
body_from_camera_q: [0.7071067811865476, 0.0, 0.0, 0.7071067811865476]
frame_rate_hz: 30
