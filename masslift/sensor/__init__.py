"""The simulated Kinect, the one camera model every package uses: ``geometry`` (poses, K,
back-projection, the robot's Kinect rig) and ``camera`` (``KinectCamera``, ``RGBDRenderer``).

Datagen renders datasets with it, the envs render their observations with it, and the
estimator back-projects with it, so training and deployment see the same sensor.
"""
