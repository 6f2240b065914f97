"""The simulated robot: PyBullet physics of a TurtleBot3 Waffle in a world.

Takes a world (``core.world``) and Twist commands; gives wheel odometry, lidar
scans, ground truth and camera images, all on a fixed 240 Hz step.
"""
