%YAML:1.0
---
image_width: 320
image_height: 240
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1.9313775496141480e+02, 0., 1.5950000000000000e+02, 0.,
       1.9313775496141480e+02, 1.1950000000000000e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -2.5000000000000000e-01, 7.0000000000000007e-02, 0., 0., 0. ]
