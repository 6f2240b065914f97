"""Recordings: MCAP files with ROS 2 (CDR) messages, written live and read back, damaged or whole.

Takes a session's messages; gives files that Foxglove, ``ros2 bag`` and
``rosbags`` read, and readers, an index and replay cursors over them.

The format apart from the encoding, as the mcap project keeps them: ``messages`` (schema
names and definitions), ``cdr`` (the CDR codec), ``writer`` (:class:`Recorder`), ``scan`` and
``reader`` (reading back, damaged or whole), ``replay`` (the state at any time), ``errors``
(the error, the MCAP magic, what damage raises), ``jsonsafe`` (payloads made plain JSON) and
``interfaces`` (:class:`SessionRecorder`, what a session calls).
"""
