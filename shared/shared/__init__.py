"""langnav contracts (messages, keys, bus port, ROS 2 codecs, settings) and the plumbing every
service runs on (the Zenoh bus, the service runner, the health probe)."""
