"""ament_python build of autotight_ros (colcon) and plain pip installs."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "autotight_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "benchmarks", "benchmarks.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/templates", glob("config/templates/*")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,  # the shipped files are read from the install prefix (autotight_ros/paths.py)
    maintainer="autotight_ros maintainers",
    maintainer_email="maintainers@autotight-ros.dev",
    description="Certified stereo and UWB localization with learned SDP constraints.",
    license="MIT",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "stereo_localizer = autotight_ros.nodes.stereo_localizer:main",
            "range_localizer = autotight_ros.nodes.range_localizer:main",
            "stereo_tag_detector = autotight_ros.nodes.stereo_tag_detector:main",
            "autotight-learn = autotight_ros.learning.cli:main",
            "autotight-bag = autotight_ros.bags.cli:main",
            "autotight-replay = autotight_ros.bags.replay_cli:main",
            "autotight-eval = autotight_ros.bags.evaluate:main",
            "autotight-study = autotight_ros.studies.cli:main",
            "autotight-calibrate = autotight_ros.bags.calibrate_cli:main",
        ],
    },
)
