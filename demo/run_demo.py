"""`make demo`: the real thing on a built-in input.

A real image (scikit-image's astronaut) seen by a moving camera, with a textured patch moving
across it (real occlusions), is published over DDS as sensor_msgs/Image; dac_node runs in a
second process; this script collects its Correspondences, OcclusionMaps and debug overlays,
scores every match against the sequence's exact motion, and writes under the output folder:
overlay PNGs, an animated GIF, summary.json and summary.md.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

#: How long to wait for dac_node's topics, s: its first start on a machine compiles the numba
#: kernels (about a minute on the 2-vCPU benchmark machine, more while it is busy).
NODE_START_TIMEOUT_S = 300.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--rate", type=float, default=10.0, help="publishing rate, Hz")
    parser.add_argument("--figure", type=Path, help="also write the middle overlay here")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    from dac_ros.image_codec import imgmsg_to_numpy
    from dac_ros.msg import Correspondences, OcclusionMaps
    from dac_ros.ros_messages import numpy_to_imgmsg
    from dac_ros.testing import astronaut_sequence

    args.out.mkdir(parents=True, exist_ok=True)
    for old in args.out.glob("overlay_*.png"):
        old.unlink()
    sequence = astronaut_sequence(args.frames, seed=0)
    params = Path(sys.prefix) / "share" / "dac_ros" / "config" / "dac.yaml"
    node_exe = Path(sys.executable).with_name("dac_node")
    print(f"starting dac_node (ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}) ...", flush=True)
    node_proc = subprocess.Popen(
        [
            str(node_exe),
            "--ros-args",
            "--params-file",
            str(params),
            "-r",
            "image:=/demo/image_raw",
            "-p",
            "stats_period:=5.0",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )

    rclpy.init()
    node = rclpy.create_node("dac_demo")
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Image, "/demo/image_raw", reliable)
    results: dict[int, dict] = {}
    overlays: dict[int, np.ndarray] = {}

    def on_corr(msg):
        results.setdefault(msg.current_sequence, {})["corr"] = msg

    def on_maps(msg):
        results.setdefault(msg.current_sequence, {})["maps"] = msg

    def on_overlay(msg):
        overlays[msg.header.stamp.nanosec // 1000 + 1000000 * msg.header.stamp.sec] = np.array(
            imgmsg_to_numpy(msg)
        )

    node.create_subscription(Correspondences, "/correspondences", on_corr, reliable)
    node.create_subscription(OcclusionMaps, "/occlusion_maps", on_maps, reliable)
    node.create_subscription(Image, "/dac_node/debug_image", on_overlay, reliable)

    def spin_for(seconds, until=lambda: False):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not until():
            rclpy.spin_once(node, timeout_sec=0.02)
        return until()

    exit_code = 0
    try:
        print(
            "waiting for dac_node (its first start on a machine compiles the numba kernels: "
            "about a minute; later starts load them from the cache) ...",
            flush=True,
        )
        up = spin_for(
            NODE_START_TIMEOUT_S,
            lambda: (
                (pub.get_subscription_count() > 0 and node.count_publishers("/correspondences") > 0)
                or node_proc.poll() is not None
            ),
        )
        if not up or node_proc.poll() is not None:
            print(
                f"dac_node did not come up within {NODE_START_TIMEOUT_S:.0f} s"
                if node_proc.poll() is None
                else f"dac_node exited with code {node_proc.returncode} before it came up",
                f"(its output: {args.out / 'dac_node.log'})",
                file=sys.stderr,
            )
            return 1
        spin_for(1.0)  # let the debug-image subscription match too
        started = time.monotonic()
        stamps = []
        for t, frame in enumerate(sequence.frames):
            msg = numpy_to_imgmsg(frame, "mono8")
            sec = 1000 + t / args.rate
            msg.header.stamp.sec, msg.header.stamp.nanosec = int(sec), round((sec % 1) * 1e9)
            msg.header.frame_id = "demo_camera"
            stamps.append(msg.header.stamp)
            tick = time.monotonic()
            pub.publish(msg)
            if t > 0:  # wait for this pair's result (the node keeps only the latest frame)
                spin_for(5.0, lambda t=t: "maps" in results.get(t, {}) and "corr" in results[t])
            spin_for(max(0.0, 1.0 / args.rate - (time.monotonic() - tick)))
        spin_for(2.0, lambda: len(overlays) >= len(sequence.frames) - 1)
        wall = time.monotonic() - started

        rows = []
        for t in range(1, len(sequence.frames)):
            entry = results.get(t)
            if not entry or "corr" not in entry or "maps" not in entry:
                rows.append({"frame": t, "missing": True})
                continue
            corr = entry["corr"]
            p1 = np.column_stack([corr.previous_x, corr.previous_y])
            p2 = np.column_stack([corr.current_x, corr.current_y])
            m = np.column_stack([corr.match_previous, corr.match_current]).astype(int)
            correct = sequence.correct(t - 1, p1[m[:, 0]], p2[m[:, 1]])
            _, visible = sequence.expected(t - 1, p1)
            occluded1 = np.array(entry["maps"].previous_state) == OcclusionMaps.OCCLUDED
            rows.append(
                {
                    "frame": t,
                    "features": len(p2),
                    "matches": len(m),
                    "correct": int(correct.sum()),
                    "precision": float(correct.mean()) if len(m) else 0.0,
                    "occluded_previous": int(occluded1.sum()),
                    "occluded_current": int((np.array(entry["maps"].current_state) == 0).sum()),
                    "truly_hidden_flagged": float(occluded1[~visible].mean())
                    if (~visible).any()
                    else None,
                    "epochs": corr.epochs,
                    "converged": corr.converged,
                    "processing_ms": round(corr.processing_time_ms, 2),
                }
            )
        frame_keys = sorted(overlays)
        for k, key in enumerate(frame_keys):
            cv2.imwrite(str(args.out / f"overlay_{k + 1:03d}.png"), overlays[key])
        if args.figure is not None and frame_keys:  # the README's picture (make docs-figures)
            cv2.imwrite(str(args.figure), overlays[frame_keys[len(frame_keys) // 2]])
        if frame_keys:
            from PIL import Image as PILImage

            pictures = [
                PILImage.fromarray(cv2.cvtColor(overlays[k], cv2.COLOR_BGR2RGB)).resize((320, 240))
                for k in frame_keys
            ]
            pictures[0].save(
                args.out / "overlay.gif",
                save_all=True,
                append_images=pictures[1:],
                duration=int(1000 / args.rate),
                loop=0,
            )
        done = [r for r in rows if not r.get("missing")]
        summary = {
            "frames_published": len(sequence.frames),
            "pairs_received": len(done),
            "pairs_missing": len(rows) - len(done),
            "matches_per_pair_median": float(np.median([r["matches"] for r in done]))
            if done
            else 0,
            "correct_match_rate": (
                sum(r["correct"] for r in done) / max(sum(r["matches"] for r in done), 1)
            ),
            "correct_per_pair_median": float(np.median([r["correct"] for r in done]))
            if done
            else 0,
            # both frames of each pair, as dac_node's statistics line counts "occluded"
            "occluded_both_median": float(
                np.median([r["occluded_previous"] + r["occluded_current"] for r in done])
            )
            if done
            else 0,
            "hidden_features_flagged_occluded": float(
                np.mean(
                    [
                        r["truly_hidden_flagged"]
                        for r in done
                        if r["truly_hidden_flagged"] is not None
                    ]
                )
            )
            if done
            else 0,
            "node_processing_ms_median": float(np.median([r["processing_ms"] for r in done]))
            if done
            else 0,
            "node_fps_capacity": 1000.0 / max(np.median([r["processing_ms"] for r in done]), 1e-9)
            if done
            else 0,
            "wall_time_s": round(wall, 2),
            "overlay_frames": len(frame_keys),
            "per_pair": rows,
        }
        (args.out / "summary.json").write_text(json.dumps(summary, indent=1))
        lines = [
            "# dac_ros demo",
            "",
            f"{summary['pairs_received']} of {len(rows)} frame pairs processed by dac_node "
            f"over DDS; {summary['overlay_frames']} overlay frames (`overlay_*.png`, "
            "`overlay.gif`).",
            "",
            "- correct-match rate (3 px, against the known motion): "
            f"**{100 * summary['correct_match_rate']:.1f} %**",
            f"- matches per pair (median): {summary['matches_per_pair_median']:.0f}, correct: "
            f"{summary['correct_per_pair_median']:.0f}",
            "- features hidden by the moving patch that DAC marked occluded: "
            f"{100 * summary['hidden_features_flagged_occluded']:.0f} %",
            "- occluded features per pair (median, both frames, as dac_node's statistics "
            f"count them): {summary['occluded_both_median']:.0f}",
            "- node processing time per pair (median): "
            f"{summary['node_processing_ms_median']:.1f} ms "
            f"(~{summary['node_fps_capacity']:.0f} fps)",
            "",
            "| pair | matches | correct | precision | occluded prev/cur | epochs | ms |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in done:
            lines.append(
                f"| {r['frame']} | {r['matches']} | {r['correct']} | {r['precision']:.3f} | "
                f"{r['occluded_previous']}/{r['occluded_current']} | {r['epochs']} | "
                f"{r['processing_ms']:.1f} |"
            )
        (args.out / "summary.md").write_text("\n".join(lines) + "\n")
        print("\n".join(lines[:9]))
        print(f"\nwritten to {args.out}/ (summary.md, summary.json, overlay.gif, overlay_*.png)")
        if summary["pairs_missing"]:
            print(f"warning: {summary['pairs_missing']} pairs produced no result", file=sys.stderr)
            exit_code = 1
    finally:
        node.destroy_node()
        rclpy.shutdown()
        node_proc.send_signal(signal.SIGINT)
        try:
            output, _ = node_proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            node_proc.kill()
            output, _ = node_proc.communicate()
        (args.out / "dac_node.log").write_text(output)
    return exit_code


if __name__ == "__main__":
    raise SystemExit(main())
