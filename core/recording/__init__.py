"""Recordings: MCAP files with ROS 2 (CDR) messages, written live and read back, damaged or whole.

Takes a session's messages; gives files that Foxglove, ``ros2 bag`` and
``rosbags`` read, and readers, an index and replay cursors over them.
"""
