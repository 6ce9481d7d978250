"""Answers one std_srvs/Trigger call on ``probe``, then prints how long sending the answer took.

Started by tests/test_dds_profile.py, whose caller's response reader never
matches (it asks for TRANSIENT_LOCAL, the server offers VOLATILE), so the
send waits the response writer's whole max_blocking_time, which the Fast DDS
profile in the environment sets, and then gives up.
"""

import time

import rclpy
from std_srvs.srv import Trigger


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("response_wait_server")
    answered = []
    node.create_service(Trigger, "probe", lambda request, response: answered.append(True) or response)
    print("ready", flush=True)
    while not answered:
        start = time.monotonic()
        # The executor sends the answer inside the same spin that runs the callback.
        rclpy.spin_once(node, timeout_sec=0.1)
    print(f"send_response_s {time.monotonic() - start:.3f}", flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
