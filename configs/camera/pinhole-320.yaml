# A 320x240 downward camera, ~92 deg horizontal field of view, mild barrel distortion.
# OpenCV conventions (docs/camera.md): K row-major in pixels, pixel centres at integer coordinates,
# distortion = cv2 radial-tangential (k1 k2 p1 p2 k3). Mounting: looking straight down, image up = body forward.
name: pinhole-320
model: pinhole
image_width: 320
image_height: 240
camera_matrix: [160.0, 0.0, 159.5, 0.0, 160.0, 119.5, 0.0, 0.0, 1.0]
distortion_coefficients: [-0.05, 0.01, 0.0, 0.0, 0.0]
body_from_camera_q: [0.7071067811865476, 0.0, 0.0, 0.7071067811865476]
frame_rate_hz: 30
