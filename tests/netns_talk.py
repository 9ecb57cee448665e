"""One end of the hosts-mode check: ``pub`` publishes std_msgs/String on /mtd_talk until killed; ``sub``
exits 0 on the first message (printing it), 3 if none came within ``--timeout`` seconds.

    python tests/netns_talk.py pub|sub [--timeout S] [--dds-address IP --dds-peers IP,...]
"""

from __future__ import annotations

import sys
import time

import mtd_ros_nodes  # noqa: F401  (the DDS profile, before rclpy)
from mtd_ros_nodes.dds import pop_dds_options, use_hosts


def main() -> int:
    args, address, peers = pop_dds_options(sys.argv[1:])
    if address:
        use_hosts(address, peers or "")
    import rclpy
    from std_msgs.msg import String

    from mtd_ros_nodes.ros_common import reliable_qos

    role = args[0]
    timeout = float(args[args.index("--timeout") + 1]) if "--timeout" in args else 30.0
    rclpy.init()
    node = rclpy.create_node(f"talk_{role}")
    got: list[str] = []
    if role == "pub":
        pub = node.create_publisher(String, "mtd_talk", reliable_qos())
        n = 0
        while True:
            pub.publish(String(data=f"hello {n}"))
            n += 1
            rclpy.spin_once(node, timeout_sec=0.1)
    node.create_subscription(String, "mtd_talk", lambda m: got.append(m.data), reliable_qos())
    deadline = time.monotonic() + timeout
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(got[0] if got else "nothing received", flush=True)
    return 0 if got else 3


if __name__ == "__main__":
    sys.exit(main())
