from glob import glob

from setuptools import find_packages, setup

PACKAGE = "beam_comfort_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="beam_comfort_ros maintainers",
    maintainer_email="beam-comfort@example.org",
    description="On-board ride-comfort estimation for railway cars (ROS 2 Jazzy).",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "comfort_node = beam_comfort_ros.ros.node:main",
            "beam-comfort = beam_comfort_ros.cli.main:main",
        ],
    },
)
