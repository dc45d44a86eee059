"""dac_ros: feature matching between consecutive frames with the Double Asynchronous Competitor.

The algorithm core (``susan``, ``attributes``, ``dac``, ``pipeline``) imports numpy and OpenCV
only; the ROS adapters (node, bag tools) live in their own modules. The generated message
classes are in ``dac_ros.msg`` (``Correspondences``, ``OcclusionMaps``).
"""

__version__ = "0.1.0"

