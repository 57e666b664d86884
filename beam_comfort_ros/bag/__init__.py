"""MCAP recordings compatible with rosbag2 (Jazzy), without DDS.

``schemas`` (message definitions, type hashes, QoS strings), ``cdr`` (fast codecs of the input
types), ``writer.BagWriter`` and ``reader.BagReader``. Importing this package loads neither
rclpy nor the ``mcap`` package; the submodules import what they need.
"""
