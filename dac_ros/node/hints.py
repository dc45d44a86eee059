"""The texts of the node's input warnings, with what to do about each (pure functions of what
the node saw, so that they read in one place).
"""

from __future__ import annotations

from ..image_codec import short_repr


def image_topics_seen(
    topics_and_types, wanted: str, input_topic: str, own_prefix: str, compressed: bool
) -> str:
    """The image topics of the ROS graph (``topics_and_types``: ``get_topic_names_and_types``)
    other than the input and the node's own (``own_prefix``), and the remap that would use
    the first, for the no-images warning.
    """
    topics = sorted(
        name
        for name, types in topics_and_types
        if wanted in types and name != input_topic and not name.startswith(own_prefix + "/")
    )
    if not topics:
        return f"No other {wanted} topic is published on this ROS_DOMAIN_ID."
    shown = ", ".join(topics[:10]) + (f" and {len(topics) - 10} more" if len(topics) > 10 else "")
    base = topics[0].removesuffix("/compressed") if compressed else topics[0]
    return f"{wanted} topics seen: {shown} (remap with --ros-args -r image:={base})"


#: Seconds ROS time may stand still under ``use_sim_time`` before the node says so.
SIM_CLOCK_WARNING = 5.0


def no_clock(seconds: float, ros_time_ns: int) -> str:
    """``use_sim_time`` on and ROS time still for ``seconds`` at ``ros_time_ns``."""
    if ros_time_ns == 0:
        where = f"no /clock message has arrived in {seconds:.0f} s"
    else:
        where = f"/clock has stood at {ros_time_ns / 1e9:.3f} s for {seconds:.0f} s"
    return (
        f"use_sim_time is true but {where}: stamps of the node's outputs and of "
        "/diagnostics stand still (its timers run on wall time). Publish /clock (dac_play "
        "--clock) or set use_sim_time:=false"
    )


def no_images(seconds: float, input_topic: str, qos, topics_seen: str) -> str:
    """No image for ``seconds`` on ``input_topic`` (subscribed with ``qos``)."""
    return (
        f"no images received after {seconds:.0f} s on {input_topic}"
        f" (subscription QoS: {qos.reliability.name.lower()},"
        f" {qos.durability.name.lower()}: a best-effort subscription accepts"
        " reliable and best-effort publishers, a reliable one only reliable ones;"
        f" check the topic name, type and ROS_DOMAIN_ID). {topics_seen}"
    )


def many_publishers(count: int, input_topic: str) -> str:
    """More than one publisher on the input, whose frames get matched with each other."""
    return (
        f"{count} publishers on {input_topic}: their frames are matched against"
        " each other as if consecutive (a frame_id change resets the matcher, the same "
        "frame_id does not); give each camera its own topic"
    )


def frames_lost(lost: int, so_far: int, input_topic: str, reliable: bool) -> str:
    """``lost`` frames missing in the publisher's sequence numbers, and the likely cause."""
    text = (
        f"{lost} frame(s) lost in transport before reaching {input_topic} (gap in "
        f"the publisher's sequence numbers; {so_far} so far). "
    )
    if not reliable:
        return text + (
            "Large images over a best-effort subscription are the usual cause: -p "
            f"qos_overrides.{input_topic}.subscription.reliability:=reliable"
        )
    return text + (
        "The subscription is already reliable: the publisher overwrote them in "
        "its history before delivery (a deeper publisher queue or a lower rate "
        "helps)"
    )


def skipped_over_budget(seconds: float, budget: float, stage: str, so_far: int) -> str:
    """A frame that ran over ``time_budget`` before DAC (skipped)."""
    return (
        f"a frame took {seconds:.2f} s, over time_budget={budget:g} s, in {stage}: "
        "skipped, not published (the next frame is matched against the previous one). "
        "Lower susan.max_features or attributes.patch_radius, or raise time_budget. "
        f"[{so_far} over budget so far]"
    )


def cut_over_budget(result, seconds: float, budget: float, so_far: int) -> str:
    """A pair (``result``, a PairResult) whose DAC was cut at ``time_budget``."""
    return (
        f"frame {result.sequence2} took {seconds:.2f} s, over time_budget={budget:g} s: "
        f"DAC stopped in epoch {result.dac.epochs} and the pair is published as not "
        f"converged ({len(result.matches)} matches). Changed settings apply from the next "
        f"frame. [{so_far} so far]"
    )


def rejected(msg, error: Exception, input_topic: str, compressed: bool, so_far: int) -> str:
    """An image message that does not decode: what it said it was, and why it was refused."""
    sizes = (
        ""
        if compressed
        else f", {getattr(msg, 'width', '?')}x{getattr(msg, 'height', '?')}"
        f" step {getattr(msg, 'step', '?')}"
    )
    encoding = short_repr(getattr(msg, "format" if compressed else "encoding", "?"))
    return (
        f"skipping image on {input_topic} (encoding {encoding}{sizes}, "
        f"{len(msg.data)} bytes): {error} [{so_far} rejected so far]"
    )


def first_image(msg, input_topic: str, compressed: bool) -> str:
    """The first image's kind and frame_id."""
    kind = (
        short_repr(msg.format)
        if compressed
        else f"{msg.width}x{msg.height} {short_repr(msg.encoding)}"
    )
    return f"first image on {input_topic}: {kind}, frame_id {short_repr(msg.header.frame_id)}"


def reset(reason: str | None, in_a_row: int, so_far: int) -> str:
    """A matcher reset, and what to check when frames keep resetting it."""
    if in_a_row >= 3:
        return (
            f"{in_a_row} frames in a row reset the matcher, so no pairs are produced (last: "
            f"{reason}): check the publisher's stamps and frame_id [{so_far} resets so far]"
        )
    return f"matcher reset: {reason} [{so_far} resets so far]"
