from glob import glob

from setuptools import find_packages, setup

package_name = "epmf_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml") + glob("config/*.xml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/rviz", glob("rviz/*.rviz")),
        ("share/" + package_name + "/foxglove", glob("foxglove/*.json")),
        ("share/" + package_name + "/models", glob("models/*.onnx") + glob("models/*.md")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="epmf_ros maintainers",
    maintainer_email="perception@epmf-ros.invalid",
    description="EPMF camera-LiDAR fusion segmentation for ROS 2",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "segmenter = epmf_ros.ros.node:main",
            "segmenter_managed = epmf_ros.ros.managed:main_managed",
            "epmf = epmf_ros.tools.cli:main",
        ],
    },
)
