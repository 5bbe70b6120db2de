"""The simulated Kinect, the one camera model every package uses.

- ``geometry``: OpenCV camera poses and their MuJoCo conversions, the intrinsics MuJoCo really
  renders with, back-projection of depth to points, and the pose of the robot's Kinect rig
  (``assets/scene/kinect_rig.xml``), from which datagen's tabletop views are derived.
- ``camera``: ``KinectCamera`` (Kinect v1 intrinsics and clip range, added to a scene with the
  principal point exact) and ``RGBDRenderer`` (RGB, planar depth and mask from MuJoCo's
  offscreen renderer, one GL context per process, glass composited over white).

Datagen renders datasets with it, the envs render their observations with it, and the
estimator back-projects with it, so training and deployment see the same sensor.
"""
