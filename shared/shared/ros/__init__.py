"""ROS 2 messages as langnav reads and writes them.

Payloads are plain CDR with the 4-byte encapsulation header, exactly what zenoh-bridge-ros2dds
puts on its keys.

- ``codec``: the type names, the typestore of a distro and :class:`~shared.ros.codec.RosCodec`
  (encode, decode and build messages through ``rosbags``);
- ``cdr``: CDR read and written directly, where rosbags cost too much (TF, goal statuses,
  cropping an image);
- ``images``: Image and CompressedImage to and from arrays, and encoded image sizes;
- ``convert``: stamps, camera info, TF, poses and paths to and from our models;
- ``codes``: action status codes and Nav2's error codes, in words.
"""
