"""Checks a running dac_node from outside, as a ROS user's tools would: rclpy and the standard
message types only (lifecycle_msgs, diagnostic_msgs, sensor_msgs, visualization_msgs), no
dac_ros import. Prints one JSON object with what it saw; the test judges it.

usage: check_managed_node.py lifecycle NODE   (NODE: the node's fully qualified name)
       check_managed_node.py diagnostics NODE

Every wait is for a condition (a message, a state, a match of publisher and subscription),
with a generous limit that only ends a run that is broken.
"""

from __future__ import annotations

import json
import sys
import time

import cv2
import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from skimage import data
from visualization_msgs.msg import ImageMarker

LIMIT = 120.0  # s: only a broken run waits this long
STEP = 3  # px of horizontal motion per frame of the sequence


def frame(k: int, size=(240, 320)) -> np.ndarray:
    """Frame ``k`` of a pan over scikit-image's camera picture: ``STEP * k`` px to the left."""
    picture = data.camera()
    h, w = size
    return np.ascontiguousarray(picture[100 : 100 + h, 60 + STEP * k : 60 + STEP * k + w])


def image_msg(gray: np.ndarray, k: int, encoding: str = "mono8") -> Image:
    msg = Image(
        height=gray.shape[0],
        width=gray.shape[1],
        encoding=encoding,
        is_bigendian=0,
        step=gray.shape[1],
        data=gray.tobytes(),
    )
    msg.header.frame_id = "camera"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + k // 10, (k % 10) * 100_000_000
    return msg


class Checker:
    def __init__(self, node_name: str):
        self.node = rclpy.create_node("dac_checker")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.node_name = node_name
        namespace = node_name.rsplit("/", 1)[0]
        self.image_pub = self.node.create_publisher(
            Image,
            f"{namespace}/image",
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
        )
        self.statuses: list = []
        self.markers: list = []
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.statuses.append, 50)
        self.markers_sub = self.node.create_subscription(
            ImageMarker, f"{node_name}/image_markers", self.markers.append, 50
        )
        self.get_state = self.node.create_client(GetState, f"{node_name}/get_state")
        self.change_state = self.node.create_client(ChangeState, f"{node_name}/change_state")

    def spin_until(self, condition, what: str):
        deadline = time.monotonic() + LIMIT
        while not condition():
            if time.monotonic() > deadline:
                raise TimeoutError(f"gave up waiting for {what}")
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, client, request):
        self.spin_until(lambda: client.service_is_ready(), f"{client.srv_name}")
        future = client.call_async(request)
        self.spin_until(future.done, f"an answer of {client.srv_name}")
        return future.result()

    def state(self) -> str:
        return self.call(self.get_state, GetState.Request()).current_state.label

    def transition(self, transition_id: int) -> bool:
        request = ChangeState.Request(transition=Transition(id=transition_id))
        return self.call(self.change_state, request).success

    # --- /diagnostics -------------------------------------------------------------------
    def our_statuses(self, since: int = 0):
        for array in self.statuses[since:]:
            for status in array.status:
                if status.name.startswith(self.node_name.rsplit("/", 1)[1] + ":"):
                    yield status

    def wait_status(self, what: str, test) -> dict:
        """The first status from now on for which ``test(status)`` holds, as a dict."""
        since = len(self.statuses)
        found = []

        def seen():
            found.extend(s for s in self.our_statuses(since) if test(s))
            return bool(found)

        self.spin_until(seen, what)
        status = found[0]
        return {
            "level": int.from_bytes(status.level, "little"),
            "name": status.name,
            "message": status.message,
            "hardware_id": status.hardware_id,
            "values": {kv.key: kv.value for kv in status.values},
        }

    def processed(self) -> int:
        """The node's ``processed`` counter from its latest status (-1 before any)."""
        last = None
        for status in self.our_statuses():
            last = status
        if last is None:
            return -1
        values = {kv.key: kv.value for kv in last.values}
        return int(values.get("processed (since start)", -1))

    def send_and_wait(self, msg: Image, processed: int) -> None:
        """Publish one frame and wait until the node's counters say it was processed."""
        self.image_pub.publish(msg)
        self.spin_until(
            lambda: self.processed() >= processed, f"the node to have processed {processed} frames"
        )


def marker_summary(markers) -> list[dict]:
    """Per "matches" marker: its stamp and the median displacement of its segments."""
    rows = []
    for marker in markers:
        if marker.ns != "matches" or not marker.points:
            continue
        ends = np.array([(p.x, p.y) for p in marker.points])
        motion = ends[1::2] - ends[0::2]
        rows.append(
            {
                "stamp": [marker.header.stamp.sec, marker.header.stamp.nanosec],
                "matches": len(motion),
                "dx": float(np.median(motion[:, 0])),
                "dy": float(np.median(motion[:, 1])),
            }
        )
    return rows


def check_lifecycle(checker: Checker) -> dict:
    seen: dict = {"states": [checker.state()]}
    seen["activate_unconfigured"] = checker.transition(Transition.TRANSITION_ACTIVATE)
    seen["states"].append(checker.state())
    seen["configure"] = checker.transition(Transition.TRANSITION_CONFIGURE)
    seen["states"].append(checker.state())
    seen["inactive_status"] = checker.wait_status(
        "an 'inactive' status", lambda s: s.message.startswith("inactive")
    )
    seen["subscribers_while_inactive"] = checker.image_pub.get_subscription_count()
    processed = 0
    for phase, frames in (("first", range(0, 5)), ("second", range(7, 10))):
        seen[f"activate_{phase}"] = checker.transition(Transition.TRANSITION_ACTIVATE)
        seen["states"].append(checker.state())
        checker.spin_until(
            lambda: (
                checker.image_pub.get_subscription_count() > 0
                and checker.markers_sub.get_publisher_count() > 0
            ),
            "the node's image subscription and markers publisher",
        )
        for k in frames:
            processed += 1
            checker.send_and_wait(image_msg(frame(k), k), processed)
        seen[f"deactivate_{phase}"] = checker.transition(Transition.TRANSITION_DEACTIVATE)
        seen["states"].append(checker.state())
        checker.spin_until(
            lambda: checker.image_pub.get_subscription_count() == 0, "the image subscription to go"
        )
        if phase == "first":  # frames 5 and 6 go out while nobody listens
            for k in (5, 6):
                checker.image_pub.publish(image_msg(frame(k), k))
    seen["cleanup"] = checker.transition(Transition.TRANSITION_CLEANUP)
    seen["states"].append(checker.state())
    seen["shutdown"] = checker.transition(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
    # finalized, the node exits: its services go away
    checker.spin_until(lambda: not checker.get_state.service_is_ready(), "the node to exit")
    seen["markers"] = marker_summary(checker.markers)
    return seen


def check_diagnostics(checker: Checker) -> dict:
    seen: dict = {}
    seen["silent"] = checker.wait_status(
        "an ERROR for the silent input", lambda s: s.level == b"\x02"
    )
    checker.spin_until(
        lambda: checker.image_pub.get_subscription_count() > 0, "the node's image subscription"
    )
    for k in range(4):
        checker.send_and_wait(image_msg(frame(k), k), k + 1)
    seen["running"] = checker.wait_status(
        "an OK with pairs", lambda s: s.level == b"\x00" and "pairs/s" in s.message
    )
    # A frame that cannot be decoded: WARN, and matching goes on.
    checker.image_pub.publish(image_msg(frame(4), 4, encoding="bogus"))
    seen["rejected"] = checker.wait_status(
        "a WARN for the rejected frame", lambda s: s.level == b"\x01" and "rejected" in s.message
    )
    # Overload: large frames published back to back, faster than any matching.
    big = [cv2.resize(frame(k, (480, 640)), (1280, 960)) for k in range(6)]
    for k in range(40):
        checker.image_pub.publish(image_msg(big[k % 6], 10 + k))
    seen["overload"] = checker.wait_status(
        "a WARN for the dropped frames", lambda s: s.level == b"\x01" and "dropped" in s.message
    )
    return seen


def main() -> int:
    scenario, node_name = sys.argv[1], sys.argv[2]
    rclpy.init()
    checker = Checker(node_name)
    try:
        seen = {"lifecycle": check_lifecycle, "diagnostics": check_diagnostics}[scenario](checker)
    finally:
        checker.node.destroy_node()
        rclpy.try_shutdown()
    seen["modules_of_dac_ros"] = sorted(m for m in sys.modules if m.split(".")[0] == "dac_ros")
    print(json.dumps(seen))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
