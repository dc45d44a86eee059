"""The node's results on their topics: ``correspondences`` and ``occlusion_maps`` for every
pair; ``~/debug_image``, ``~/debug_image/compressed`` and ``~/image_markers`` drawn only while
someone subscribes; and the optional Foxglove live view.
"""

from __future__ import annotations

import cv2
from sensor_msgs.msg import CompressedImage, Image
from visualization_msgs.msg import ImageMarker

from dac_ros.msg import Correspondences, OcclusionMaps

from ..live_view import LiveView
from ..ros_messages import MessageMatcher, MessagePair


class NodeOutputs:
    """The result publishers, made by ``create(msg_type, topic, qos)`` (a plain or a lifecycle
    publisher: the node's choice), and the ``live_view`` if any. Used from the worker thread
    (:meth:`publish`) and, once the worker has stopped, from the node's clean-up
    (:meth:`close`).
    """

    def __init__(self, create, qos, live_view: LiveView | None = None):
        self.correspondences_pub = create(Correspondences, "correspondences", qos)
        self.occlusion_pub = create(OcclusionMaps, "occlusion_maps", qos)
        self.debug_pub = create(Image, "~/debug_image", qos)
        self.debug_compressed_pub = create(CompressedImage, "~/debug_image/compressed", qos)
        self.markers_pub = create(ImageMarker, "~/image_markers", qos)
        self.live_view = live_view

    def publish(
        self, pair: MessagePair, pipeline: MessageMatcher, frame_id: str, latency_ms: float
    ) -> None:
        """Publish a pair's messages, and draw what someone subscribes to."""
        self.correspondences_pub.publish(pair.correspondences)
        self.occlusion_pub.publish(pair.occlusion_maps)
        self._publish_overlay(pair, pipeline)
        if self.markers_pub.get_subscription_count() > 0:
            for marker in pipeline.markers(pair):
                self.markers_pub.publish(marker)
        if self.live_view is not None:
            self.live_view.show(pair.result, pair.gray, frame_id, latency_ms)

    def _publish_overlay(self, pair: MessagePair, pipeline: MessageMatcher) -> None:
        """``~/debug_image`` and ``~/debug_image/compressed`` (jpeg), drawn once and only
        while someone subscribes to either.
        """
        raw = self.debug_pub.get_subscription_count() > 0
        packed = self.debug_compressed_pub.get_subscription_count() > 0
        if not (raw or packed):
            return
        canvas = pipeline.overlay_canvas(pair)
        if raw:
            self.debug_pub.publish(pipeline.overlay(pair, canvas))
        if packed:
            jpeg = cv2.imencode(".jpg", canvas, [cv2.IMWRITE_JPEG_QUALITY, 85])[1]
            self.debug_compressed_pub.publish(
                CompressedImage(
                    header=pair.correspondences.header,
                    format="bgr8; jpeg compressed bgr8",
                    data=jpeg.tobytes(),
                )
            )

    def close(self, destroy) -> None:
        """Remove the publishers with ``destroy(publisher)`` and stop the live view."""
        for publisher in (
            self.correspondences_pub,
            self.occlusion_pub,
            self.debug_pub,
            self.debug_compressed_pub,
            self.markers_pub,
        ):
            destroy(publisher)
        if self.live_view is not None:
            self.live_view.close()
            self.live_view = None
