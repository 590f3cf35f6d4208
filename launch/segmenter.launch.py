"""Launch the segmenter with a rig's parameter file, on a full ROS 2 install:

    ros2 launch epmf_ros segmenter.launch.py rig:=kitti
    ros2 launch epmf_ros segmenter.launch.py rig:=/path/to/my_rig.yaml points:=/velodyne_points

`rig` is a YAML in this package's config/ (by name) or a path; `points` remaps the rig's LiDAR topic.
launch and launch_ros are imported inside the function: the package itself runs without them.
"""


def generate_launch_description():
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    from launch import LaunchDescription

    def segmenter(context):
        import os

        from ament_index_python.packages import get_package_share_directory

        from epmf_ros.core.rig import load_rig

        rig = LaunchConfiguration("rig").perform(context)
        if not rig.endswith((".yaml", ".yml")):
            rig = os.path.join(get_package_share_directory("epmf_ros"), "config", rig + ".yaml")
        points = LaunchConfiguration("points").perform(context)
        remappings = [(load_rig(rig).lidar_topic, points)] if points else []
        # The file goes on the command line, not in `parameters=`: the node resolves model.path against it.
        return [Node(package="epmf_ros", executable="segmenter", name="segmenter", output="screen",
                     arguments=["--ros-args", "--params-file", rig], remappings=remappings)]

    return LaunchDescription([
        DeclareLaunchArgument("rig", default_value="kitti", description="rig YAML: a name in config/ or a path"),
        DeclareLaunchArgument("points", default_value="", description="remap the rig's LiDAR topic to this"),
        OpaqueFunction(function=segmenter),
    ])
