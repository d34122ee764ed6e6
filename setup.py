"""ament_python build of autotight_ros (colcon) and plain pip installs."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "autotight_ros"

# Library core: the estimators, SDP/certificate and learned templates (StereoLocalizer,
# RangeLocalizer). numba is the compiled hot path (kernels/).
CORE = ["numpy>=2.0", "scipy>=1.13", "cvxpy>=1.5", "clarabel>=0.9", "PyYAML>=6.0", "numba>=0.60"]
# ROS 2 Jazzy client library and messages as PyPI wheels, for a pip-only machine. On a ROS
# install (apt / rosdep, package.xml) do NOT install this extra: rclpy comes from /opt/ros.
ROS = [
    "ros-jazzy-rclpy",
    "ros-jazzy-builtin-interfaces",
    "ros-jazzy-rcl-interfaces",
    "ros-jazzy-std-msgs",
    "ros-jazzy-geometry-msgs",
    "ros-jazzy-sensor-msgs",
    "ros-jazzy-nav-msgs",
    "ros-jazzy-visualization-msgs",
    "ros-jazzy-diagnostic-msgs",
    "ros-jazzy-ament-index-python",
]
EXTRAS = {
    "ros": ROS,
    "nodes": ROS + ["opencv-python-headless>=4.8"],  # + the tag detector (cv2)
    "bags": [
        "rosbags>=0.10",
        "mcap>=1.1",
        "lz4>=4.0",  # chunk decompression with a size cap (bags/mcap_io.py)
        "zstandard>=0.20",
        "matplotlib>=3.8",
        "tqdm>=4.60",
    ],
    "eval": [
        "rosbags>=0.10",
        "mcap>=1.1",
        "lz4>=4.0",
        "zstandard>=0.20",
        "matplotlib>=3.8",
        "tqdm>=4.60",
        "dask>=2024.1",
        "distributed>=2024.1",
        "gtsam>=4.2",
        "opencv-python-headless>=4.8",
    ],
}
EXTRAS["all"] = sorted({dep for deps in EXTRAS.values() for dep in deps})

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "benchmarks", "benchmarks.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/templates", glob("config/templates/*")),
        # the launch files and the helper they load from their own directory
        (
            f"share/{PACKAGE}/launch",
            glob("launch/*.launch.py") + ["launch/autotight_launch_common.py"],
        ),
    ],
    python_requires=">=3.10",
    install_requires=CORE,
    extras_require=EXTRAS,
    zip_safe=False,  # the shipped files are read from the install prefix (autotight_ros/paths.py)
    maintainer="autotight_ros maintainers",
    maintainer_email="maintainers@autotight-ros.dev",
    description="Certified stereo and UWB localization with learned SDP constraints.",
    license="MIT",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "stereo_localizer = autotight_ros.nodes.entry:stereo_localizer",
            "range_localizer = autotight_ros.nodes.entry:range_localizer",
            "stereo_tag_detector = autotight_ros.nodes.entry:stereo_tag_detector",
            "autotight-learn = autotight_ros.learning.cli:main",
            "autotight-bag = autotight_ros.bags.cli:main",
            "autotight-replay = autotight_ros.bags.replay_cli:main",
            "autotight-eval = autotight_ros.bags.evaluate:main",
            "autotight-study = autotight_ros.studies.cli:main",
            "autotight-calibrate = autotight_ros.bags.calibrate_cli:main",
        ],
    },
)
