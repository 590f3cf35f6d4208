"""Launch the segmenter with a rig's parameter file, on a full ROS 2 install:

    ros2 launch epmf_ros segmenter.launch.py              # rig:=synthetic, the shipped model
    ros2 launch epmf_ros segmenter.launch.py rig:=kitti
    ros2 launch epmf_ros segmenter.launch.py rig:=/path/to/my_rig.yaml points:=/velodyne_points
    ros2 launch epmf_ros segmenter.launch.py rig:=nuscenes managed:=true autostart:=true rviz:=true
    ros2 launch epmf_ros segmenter.launch.py enclave:=/epmf/segmenter    # under SROS2 (README "Security")

`rig` is a YAML in this package's config/ (by name) or a path; `points` remaps the rig's LiDAR topic.
`managed:=true` starts `segmenter_managed` as a launch_ros LifecycleNode (unconfigured; `autostart:=true`
configures it and, once inactive, activates it, through the lifecycle transition events); `rviz:=true`
starts rviz2 with the layout of the chosen rig (epmf_ros/ros/layouts.py renders it; share/epmf_ros/rviz
holds the default rig's). `enclave:=/epmf/segmenter` runs the node in that SROS2 enclave (`--ros-args
--enclave`; the keystore and the switches come from ROS_SECURITY_KEYSTORE, ROS_SECURITY_ENABLE and
ROS_SECURITY_STRATEGY). launch and launch_ros are imported inside the functions: the package itself runs
without them.
"""


def generate_launch_description():
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration

    from launch import LaunchDescription

    def truth(context, name: str) -> bool:
        return LaunchConfiguration(name).perform(context).lower() in ("true", "1", "yes")

    def segmenter(context):
        import os
        import tempfile

        from ament_index_python.packages import get_package_share_directory
        from launch_ros.actions import LifecycleNode, Node

        from epmf_ros.core.rig import load_rig

        rig_file = LaunchConfiguration("rig").perform(context)
        if not rig_file.endswith((".yaml", ".yml")):
            rig_file = os.path.join(get_package_share_directory("epmf_ros"), "config", rig_file + ".yaml")
        rig = load_rig(rig_file)
        points = LaunchConfiguration("points").perform(context)
        remappings = [(rig.lidar_topic, points)] if points else []
        # The file goes on the command line, not in `parameters=`: the node resolves model.path against it.
        common = dict(package="epmf_ros", name="segmenter", output="screen", remappings=remappings,
                      arguments=["--ros-args", "--params-file", rig_file],
                      ros_arguments=enclave_arguments(LaunchConfiguration("enclave").perform(context)))
        actions = []
        if truth(context, "managed"):
            node = LifecycleNode(executable="segmenter_managed", namespace="", **common)
            actions += [node, *(_autostart(node) if truth(context, "autostart") else [])]
        else:
            actions.append(Node(executable="segmenter", **common))
        if truth(context, "rviz"):
            from epmf_ros.ros.layouts import rviz_config

            layout = os.path.join(tempfile.mkdtemp(prefix="epmf_rviz_"), "segmenter.rviz")
            with open(layout, "w") as out:
                out.write(rviz_config(rig))
            actions.append(Node(package="rviz2", executable="rviz2", name="rviz2", arguments=["-d", layout]))
        return actions

    return LaunchDescription([
        DeclareLaunchArgument("rig", default_value="synthetic",
                              description="rig YAML: a name in config/ or a path (synthetic: the shipped model)"),
        DeclareLaunchArgument("points", default_value="", description="remap the rig's LiDAR topic to this"),
        DeclareLaunchArgument("managed", default_value="false",
                              description="start segmenter_managed, a lifecycle node (unconfigured)"),
        DeclareLaunchArgument("autostart", default_value="false",
                              description="with managed:=true, configure and then activate it"),
        DeclareLaunchArgument("rviz", default_value="false", description="start rviz2 with the rig's layout"),
        DeclareLaunchArgument("enclave", default_value="",
                              description="SROS2 enclave of the node, e.g. /epmf/segmenter (empty: none)"),
        OpaqueFunction(function=segmenter),
    ])


def enclave_arguments(enclave: str) -> list[str]:
    """The node's `--enclave` ROS argument, none for an empty `enclave:=`."""
    enclave = enclave.strip()
    return ["--enclave", enclave] if enclave else []


def _autostart(node):
    """configure at once, activate when the node reports inactive (launch_ros' lifecycle events)."""
    from launch.actions import EmitEvent, RegisterEventHandler
    from launch.events import matches_action
    from launch_ros.event_handlers import OnStateTransition
    from launch_ros.events.lifecycle import ChangeState
    from lifecycle_msgs.msg import Transition

    def change(transition: int):
        return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node), transition_id=transition))

    return [
        # From configuring only: a later deactivate (also to inactive) must stay deactivated.
        RegisterEventHandler(OnStateTransition(target_lifecycle_node=node, start_state="configuring",
                                               goal_state="inactive",
                                               entities=[change(Transition.TRANSITION_ACTIVATE)])),
        change(Transition.TRANSITION_CONFIGURE),
    ]
