%YAML:1.0
---
# Frontal camera of the simulator (vnav-sim CameraConfig::front_default: 640x480,
# 92 deg diagonal field of view like the AR.Drone 2.0's, wide-angle barrel lens),
# OpenCV calibration format. A real camera: replace with `vnav calibrate` output.
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 3.8627550992282960e+02, 0., 319.5, 0., 3.8627550992282960e+02, 239.5, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -2.5000000000000000e-01, 7.0000000000000007e-02, 0., 0., 0. ]
