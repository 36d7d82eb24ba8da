# The camera that sees assets/sample/frame.png (a ROS camera_info YAML with a pose;
# docs/camera.md): 384 x 256 px, f = 300 px, 1.0 m above the ground, pitched down 25 degrees.
image_width: 384
image_height: 256
camera_matrix: {rows: 3, cols: 3, data: [300, 0, 192, 0, 300, 128, 0, 0, 1]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}
pose:
  translation: [0.0, 0.0, 1.0]
  rpy_deg: [0, 25, 0]
