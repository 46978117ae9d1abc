"""The overhead camera: capture, calibration, detection, tracking, and a renderer that
draws synthetic frames for tests and the hardware-in-the-loop run.

Modules: ``capture`` (latest-frame grabber thread), ``calibration`` (image <-> tank
homography, point undistortion, saving corners), ``detect`` (ArUco and colour
detectors), ``tracker`` (constant-velocity filter per object), ``render`` (synthetic
camera), ``bench`` (speed and accuracy on rendered frames).
"""
