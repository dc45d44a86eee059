"""Command lines ``dac_bag`` (offline processing) and ``dac_play`` (replay onto a topic)."""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
from pathlib import Path

from ..heap import keep_freed_memory
from .common import BagError, BagOptions, Interrupted, request_stop
from .processing import process_bag
from .replay import PlayOptions, play_bag


def _in_finaliser(frame) -> bool:
    """Whether ``frame`` runs inside a ``__del__``: an exception raised there is printed as
    "Exception ignored in ..." with a traceback and dropped, so a signal handler only asks
    for the stop there (the next check raises it).
    """
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


def _raise_interrupted(signum, frame):
    request_stop(signal.Signals(signum).name)
    if not _in_finaliser(frame):
        raise Interrupted(signal.Signals(signum).name)


def _raise_keyboard_interrupt(signum, frame):
    request_stop("SIGINT")
    if not _in_finaliser(frame):
        raise KeyboardInterrupt


def install_sigterm_handler():
    """SIGTERM (docker stop, systemd) ends a run as Ctrl-C does: the bag is closed and marked
    partial. Both also set :data:`~dac_ros.bags.STOP`, so the run stops at the next record
    (DAC within milliseconds) even if the exception was swallowed where it landed. Ctrl-C is
    left alone where it is ignored (a background job). Returns the previous SIGTERM handler.
    """
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, _raise_keyboard_interrupt)
    return signal.signal(signal.SIGTERM, _raise_interrupted)


def _dac_bag_parser() -> argparse.ArgumentParser:
    """``dac_bag``'s arguments."""
    parser = argparse.ArgumentParser(
        prog="dac_bag",
        description=(
            "Run SUSAN + DAC on every consecutive pair of an image topic of a bag and write the "
            "correspondences and occlusion maps to a new rosbag2. With --out-dir: many bags (or "
            "folders of bags), one output each, on --jobs processes; a re-run skips the bags "
            "whose output is complete. dac_bag --recover BAG... makes MCAP outputs that were cut "
            "short (a full disk, a killed run) readable."
        ),
    )
    parser.add_argument("input_bag", type=Path, nargs="+", help="bag, or (--out-dir) folder")
    parser.add_argument("--topic", required=True, help="sensor_msgs/Image or CompressedImage topic")
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--out", type=Path, help="output bag (folder), for one input bag")
    where.add_argument(
        "--out-dir",
        type=Path,
        help="folder for one output bag per input, summary.json and summary.csv",
    )
    _add_batch_arguments(parser)
    _add_input_arguments(parser)
    parser.add_argument("--params", type=Path, help="ROS 2 parameter file (config/dac.yaml form)")
    parser.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3")
    parser.add_argument("--debug-image", action="store_true", help="also write the overlays")
    parser.add_argument(
        "--image-markers",
        action="store_true",
        help="also write visualization_msgs/ImageMarker records of the matches",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace an existing output (--out-dir: redo complete bags too)",
    )
    return parser


def _add_batch_arguments(parser: argparse.ArgumentParser) -> None:
    """``dac_bag --out-dir``'s arguments: where the work units run, and whether bags are cut."""
    parser.add_argument("--jobs", type=int, help="processes for --out-dir (default: all cores)")
    parser.add_argument(
        "--whole-bags",
        action="store_true",
        help=(
            "with --out-dir: never cut a bag into chunks (with the defaults the pairs after each "
            "chunk boundary of a cut bag are as good as a one-process run's but not the same; "
            "whole, they are the same, and one bag keeps one core busy)"
        ),
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help=(
            "with --out-dir: run the work units on the workers of this Dask scheduler "
            "(tcp://HOST:PORT; needs dac_ros[dask] here and dac_ros on the workers) instead of "
            "--jobs local processes; this process reads the results and writes the outputs"
        ),
    )


def _add_input_arguments(parser: argparse.ArgumentParser) -> None:
    """``dac_bag``'s arguments on what is read beside the images, and how."""
    parser.add_argument(
        "--camera-info-topic",
        help=(
            "sensor_msgs/CameraInfo topic for the normalised coordinates (default: the one beside "
            "--topic, e.g. /cam/camera_info for /cam/image_raw, if the bag has it; '' for none)"
        ),
    )
    parser.add_argument(
        "--imu-topic",
        help=(
            "sensor_msgs/Imu topic: each pair's rotation from the gyro becomes its prior (needs "
            "camera_info; imu.* settings from --params: time_offset, camera_from_imu, max_gap)"
        ),
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help=(
            "per bag: 1 (default) decodes, detects and matches each frame in turn; 2 detects the "
            "next frame in a worker process meanwhile (the same output); 0 = the cores, at most 2"
        ),
    )


def dac_bag_main(argv=None) -> int:
    """``dac_bag``: exit code 0 complete, 1 partial after a failure, 130 interrupted, 2 bad
    input or arguments. ``dac_bag --recover BAG...``: :func:`recover_main`.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    keep_freed_memory()
    if "--recover" in argv:
        return recover_main([a for a in argv if a != "--recover"])
    parser = _dac_bag_parser()
    args = parser.parse_args(argv)
    if args.out is not None and len(args.input_bag) != 1:
        parser.error("--out takes one input bag; use --out-dir for several")
    if args.jobs is not None and args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    if args.scheduler is not None and args.out_dir is None:
        parser.error("--scheduler needs --out-dir")
    if args.scheduler is not None and args.jobs is not None:
        parser.error("--scheduler and --jobs exclude each other: the cluster's workers do the work")
    if args.threads < 0:
        parser.error(f"--threads must be >= 0, got {args.threads}")
    from ..config import settings_from_file

    install_sigterm_handler()
    if args.out_dir is not None:
        return _many_bags(args)
    try:
        settings = settings_from_file(args.params)
        summary = process_bag(
            args.input_bag[0],
            args.topic,
            args.out,
            _bag_options(args),
            settings=settings,
            force=args.force,
        )
    except (BagError, ValueError) as error:
        print(f"dac_bag: error: {error}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Interrupted):  # before the bag was opened: nothing written
        print("dac_bag: interrupted before any output was written", file=sys.stderr)
        return 130
    print(summary.text())
    if summary.partial:
        print(
            f"dac_bag: stopped early ({summary.stopped_by}); the partial output is in "
            f"{summary.output.parent if summary.output else args.out}",
            file=sys.stderr,
        )
        interrupted = summary.stopped_by in ("interrupted", "SIGTERM")
        return 130 if interrupted else 1
    return 0


def _bag_options(args) -> BagOptions:
    """The run's options from the command line (``process_bag``'s and ``process_bags``')."""
    return BagOptions(
        storage=args.storage,
        debug_image=args.debug_image,
        image_markers=args.image_markers,
        camera_info_topic=args.camera_info_topic,
        imu_topic=args.imu_topic,
        gyro_config=_gyro_config(args),
        threads=args.threads,
    )


def _gyro_config(args):
    """The IMU's calibration (``imu.*`` of ``--params``) when ``--imu-topic`` is given."""
    if args.imu_topic is None:
        return None
    from ..config import imu_settings_from_file
    from .inputs import gyro_config_from

    return gyro_config_from(imu_settings_from_file(args.params))


def recover_main(argv) -> int:
    """``dac_bag --recover BAG...``: rewrite each cut MCAP bag from its whole records
    (:func:`~dac_ros.bags.recover_bag`). Exit code 0 when each is readable now
    (recovered, or it opened already), 1 when one could not be recovered, 2 bad arguments.
    """
    parser = argparse.ArgumentParser(
        prog="dac_bag --recover",
        description=(
            "Make MCAP bags that were cut short (a full disk, a killed run) readable: each is "
            "rewritten from its whole records, keeping whole pairs, checked, then put in place."
        ),
    )
    parser.add_argument("bag", type=Path, nargs="+", help="rosbag2 folder with an MCAP file")
    args = parser.parse_args(argv)
    from .mcap_recovery import RecoveryError, needs_recovery, recover_bag

    failed = 0
    for bag in args.bag:
        if bag.is_dir() and any(bag.glob("*.mcap")) and not needs_recovery(bag):
            print(f"{bag}: opens as it is; nothing to recover")
            continue
        try:
            print(recover_bag(bag).line())
        except RecoveryError as error:
            failed += 1
            print(f"dac_bag: cannot recover {bag}: {error}", file=sys.stderr)
    return 1 if failed else 0


def _many_bags(args) -> int:
    from ..config import settings_from_file
    from .batch import process_bags, summary_table

    outcomes = None
    try:
        settings = settings_from_file(args.params)
        with _cluster_executor(args.scheduler) as executor:
            outcomes = process_bags(
                args.input_bag,
                args.out_dir,
                settings,
                topic=args.topic,
                options=_bag_options(args),
                executor=executor,
                jobs=args.jobs,
                force=args.force,
                whole_bags=args.whole_bags,
            )
    except (BagError, ValueError) as error:
        print(f"dac_bag: error: {error}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Interrupted):
        print(
            f"dac_bag: interrupted; {args.out_dir / 'summary.json'} says what is done, and a "
            "re-run goes on from there",
            file=sys.stderr,
        )
        return 130
    print(summary_table(outcomes))
    if outcomes.summary_errors:
        return 1  # each was said on stderr
    print(f"summary: {args.out_dir / 'summary.json'}, {args.out_dir / 'summary.csv'}")
    return 0 if all(o.status in ("complete", "skipped") for o in outcomes) else 1


#: Seconds ``--scheduler`` waits for the scheduler to answer.
SCHEDULER_TIMEOUT_S = 30


@contextlib.contextmanager
def _cluster_executor(address: str | None):
    """A ``concurrent.futures`` executor on the Dask cluster at ``address`` (None: yields
    None, the local pool). A worker that dies takes its running units with it; the scheduler
    runs them again on another worker (``distributed.scheduler.allowed-failures`` times),
    so the outputs stay complete. BagError when the extra is missing or nothing answers.
    """
    if address is None:
        yield None
        return
    try:
        import distributed
    except ImportError:
        raise BagError(
            "--scheduler needs Dask's distributed package: pip install 'dac_ros[dask]'"
        ) from None
    try:
        client = distributed.Client(address, timeout=SCHEDULER_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as error:
        raise BagError(f"cannot reach the Dask scheduler at {address}: {error}") from None
    try:
        yield client.get_executor()
    finally:
        client.close()


def _dac_play_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dac_play",
        description=(
            "Publish topics of a bag in log-time order with their recorded timing (like ros2 "
            "bag play): every topic, or those given with --topic, an image topic with its "
            "camera_info and the bag's IMU topics."
        ),
    )
    parser.add_argument("input_bag", type=Path)
    parser.add_argument(
        "--topic",
        action="append",
        metavar="TOPIC",
        help=(
            "play this topic (repeat for more; an image topic brings the camera_info beside "
            "it and the bag's IMU topics, unless --only); default: every topic"
        ),
    )
    parser.add_argument(
        "--only", action="store_true", help="play the --topic topics and nothing beside them"
    )
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor (2 = twice as fast)")
    parser.add_argument("--loop", action="store_true")
    parser.add_argument(
        "--start",
        type=float,
        default=0.0,
        help="skip this many seconds (>= 0) from the first message",
    )
    parser.add_argument(
        "--clock", action="store_true", help="publish /clock for use_sim_time nodes"
    )
    parser.add_argument(
        "--remap-to",
        help="publish the image topic on this name (its camera_info beside it)",
    )
    parser.add_argument(
        "--remap",
        action="append",
        default=[],
        metavar="FROM:=TO",
        help="publish recorded topic FROM on TO (repeat for more)",
    )
    parser.add_argument("--qos", choices=("reliable", "best_effort"), default="reliable")
    parser.add_argument(
        "--wait-for-subscriber",
        type=float,
        default=5.0,
        metavar="SECONDS",
        help="wait this long for a subscriber before playing (default 5)",
    )
    return parser


def dac_play_main(argv=None) -> int:
    """``dac_play``: exit code 0 played, 2 bad input or arguments, 130 interrupted. Arguments
    after ``--ros-args`` go to rclpy.
    """
    parser = _dac_play_parser()
    args, ros_args = parser.parse_known_args(argv)
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    # Ctrl-C and SIGTERM stop the playback at once (they interrupt its waits), here, not in
    # rclpy's handlers, which would shut the context down under a publisher about to publish.
    rclpy.init(args=[sys.argv[0], *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    previous = install_sigterm_handler()
    try:
        remap = _remappings(args.remap)
        counts: dict[str, int] = {}
        options = PlayOptions(
            companions=not args.only,
            rate=args.rate,
            loop=args.loop,
            start=args.start,
            clock=args.clock,
            remap_to=args.remap_to,
            remap=remap,
            reliable=args.qos == "reliable",
            wait_for_subscriber=args.wait_for_subscriber,
        )
        count = play_bag(args.input_bag, args.topic, options, counts=counts)
        per_topic = ", ".join(f"{topic} {n}" for topic, n in sorted(counts.items()))
        print(f"dac_play: published {count} messages ({per_topic or 'none'})")
    except (BagError, ValueError) as error:
        print(f"dac_play: error: {error}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Interrupted) as stop:
        name = "SIGINT" if isinstance(stop, KeyboardInterrupt) else str(stop)
        print(f"dac_play: stopped by {name}", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        if rclpy.ok():
            rclpy.shutdown()
    return 0


def _remappings(pairs: list[str]) -> dict[str, str]:
    """``--remap FROM:=TO`` arguments as a dict; BagError for one without ``:=``."""
    remap = {}
    for pair in pairs:
        source, sep, target = pair.partition(":=")
        if not sep or not source or not target:
            raise BagError(f"--remap takes FROM:=TO, got {pair!r}")
        remap[source] = target
    return remap
