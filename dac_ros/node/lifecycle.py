"""``dac_lifecycle_node``: :class:`~dac_ros.node.dac_node.DacNode` as a managed node."""

from __future__ import annotations

from lifecycle_msgs.msg import Transition
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn

from ..live_view import LiveViewUnavailable
from .dac_node import DacNode

#: rclpy's private transition method (name-mangled), which every transition goes through: the
#: service and ``trigger_*`` alike. ``test/test_private_apis.py`` pins it.
RCLPY_CHANGE_STATE = "_LifecycleNodeMixin__change_state"

#: lifecycle_msgs/Transition ids -> their names ("configure", "activate", ...).
TRANSITION_NAMES = {
    getattr(Transition, name): name.removeprefix("TRANSITION_").lower()
    for name in dir(Transition)
    if name.startswith("TRANSITION_") and isinstance(getattr(Transition, name), int)
}


class DacLifecycleNode(LifecycleNodeMixin, DacNode):
    """``dac_node`` as a managed node (entry point ``dac_lifecycle_node``), for systems that
    bring their nodes up with a lifecycle manager (Nav2's, or ``ros2 lifecycle set``).

    Starts unconfigured, with its parameters declared. ``configure`` validates the settings
    (refused with the reason in the log: the node stays unconfigured), warms the kernels up
    and creates the publishers (inactive: nothing subscribed, nothing processed, the outputs
    are lifecycle publishers); ``activate`` subscribes and matches; ``deactivate``
    unsubscribes, finishes or cancels the frame in hand and resets the matcher, so no frame
    from before the gap is matched with one after it; ``cleanup`` returns to unconfigured;
    ``shutdown`` from any state ends it (``finalized`` is set, and ``dac_lifecycle_node``
    exits 0, as a finalized node can do nothing more). A transition the current state does
    not have is refused with its name and the ones it has. ``/diagnostics`` reports from
    configure on (OK, "inactive" while inactive). The services are rclpy's: ``~/change_state``,
    ``~/get_state``, ``~/get_available_states``, ``~/get_available_transitions``.
    """

    def __init__(self, **kwargs):
        DacNode.__init__(self, start=False, **kwargs)
        LifecycleNodeMixin.__init__(self)
        self.finalized = False

    def _LifecycleNodeMixin__change_state(self, transition_id: int) -> TransitionCallbackReturn:
        """Rclpy's transition, after a check that the current state has it: rcl would refuse
        it with "No transition matching 3 found for current state unconfigured".
        """
        state = self._state_machine.current_state[1]
        available = {t[0]: t[1] for t in self._state_machine.available_transitions}
        if transition_id not in available:
            name = TRANSITION_NAMES.get(transition_id, f"transition {transition_id}")
            has = ", ".join(sorted(set(available.values()))) or "none"
            advice = " (configure it first)" if state == "unconfigured" else ""
            self.get_logger().error(
                f"cannot {name} a node that is {state}{advice}; from {state}: {has}"
            )
            return TransitionCallbackReturn.ERROR
        return getattr(LifecycleNodeMixin, RCLPY_CHANGE_STATE)(self, transition_id)

    def _create_output(self, msg_type, topic: str, qos):
        return self.create_lifecycle_publisher(
            msg_type, topic, qos, qos_overriding_options=self._qos_overrides
        )

    def _destroy_output(self, publisher) -> None:
        self.destroy_lifecycle_publisher(publisher)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Validate the settings, warm up, create the publishers; FAILURE (with the reason)."""
        try:
            self._configure()
        except ValueError as error:
            what = "" if isinstance(error, LiveViewUnavailable) else "invalid parameter: "
            self.get_logger().error(
                f"configure refused, {what}{error}; still "
                "unconfigured (set the parameter and configure again)"
            )
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info(
            f"configured: {self.threads} thread"
            f"{'s' if self.threads > 1 else ''}, publishers ready; "
            f"activate to subscribe to {self.input_topic}"
        )
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Activate the publishers, then subscribe and start the worker threads."""
        result = super().on_activate(state)  # the lifecycle publishers first
        self._activate()
        self.announce()
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Unsubscribe, end the frame in hand and reset the matcher."""
        self._deactivate()
        self.get_logger().info(f"deactivated (unsubscribed, matcher reset): {self.summary()}")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Destroy the publishers and services: back to unconfigured."""
        self._cleanup()
        self.get_logger().info("cleaned up: unconfigured")
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop from any state, with the summary; ``finalized`` tells the spin loop to end."""
        self.stop(summary=True)
        self.finalized = True
        self.get_logger().info("shut down: finalized, exiting")
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop without a summary and return to unconfigured."""
        self.stop(summary=False)
        return TransitionCallbackReturn.SUCCESS  # back to unconfigured
