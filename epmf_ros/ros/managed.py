"""`segmenter_managed`: the segmenter as a lifecycle (managed) node, for stacks that bring perception up
in order and take it down without ending the process (`ros2 lifecycle set /segmenter configure`, launch_ros'
LifecycleNode).

A second executable rather than `-p managed:=true`: the unmanaged `segmenter` keeps its start-up exactly as
it was, and what kind of node a process is never depends on a parameter read after the node exists.
Transitions run `Segmenter`'s steps: configure loads and validates the rig and the model and builds the
engine (a failure is logged as one error line, shown on /diagnostics, and leaves the node unconfigured),
activate subscribes and switches the lifecycle publishers on, deactivate unsubscribes and switches them
off (the model stays loaded), cleanup releases the model, shutdown works from any state.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn

from epmf_ros.base.errors import InputError
from epmf_ros.ros.node import Segmenter, main
from epmf_ros.ros.qos import output_qos, overriding
from epmf_ros.ros.startup import GivenPath


class ManagedSegmenter(LifecycleNodeMixin, Segmenter):
    """Starts unconfigured, with its parameters given (checked at configure) and /diagnostics on."""

    def __init__(self, params_file: Path | None = None, paths: tuple[GivenPath, ...] = ()):
        Segmenter.__init__(self, params_file, managed=True, paths=paths)
        LifecycleNodeMixin.__init__(self)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.configure()
        except Exception as error:  # InputError, or ONNX Runtime refusing the model: one line either way
            words = str(error).strip().splitlines()
            reason = words[0] if isinstance(error, InputError) and words else \
                f"{type(error).__name__}: {words[0] if words else ''}"
            self.cleanup()
            self.failure = reason
            self.get_logger().error(f"configure failed: {reason}")
            return TransitionCallbackReturn.FAILURE
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.activate()
        return super().on_activate(state)  # the lifecycle publishers go on

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.deactivate()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.cleanup()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.state == "active":
            self.deactivate()
        if self.rig is not None:
            self.cleanup()
        self.state = "finalized"
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.on_shutdown(state)
        self.state = "unconfigured"
        return TransitionCallbackReturn.SUCCESS  # back to unconfigured, ready to configure again

    def _output_publisher(self, msg_type: type, topic: str, depth: int) -> Any:
        publisher = self.create_lifecycle_publisher(msg_type, topic, output_qos(depth),
                                                    qos_overriding_options=overriding())
        if self.state == "active":  # an overlay switched on live while active
            publisher.on_activate(None)
        return publisher

    def _destroy_output_publisher(self, publisher: Any) -> None:
        self.destroy_lifecycle_publisher(publisher)


def main_managed(argv: list[str] | None = None) -> int:
    """The `segmenter_managed` console script: as `segmenter`, starting unconfigured."""
    return main(argv, make_node=ManagedSegmenter)


if __name__ == "__main__":
    sys.exit(main_managed())
