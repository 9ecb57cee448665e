"""rclpy nodes of the stack: thin adapters from topics to mtd_ros objects.

Importing the package keeps DDS discovery on loopback unless the user chose
otherwise; every node module is imported through it, before rclpy loads.
"""

import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
