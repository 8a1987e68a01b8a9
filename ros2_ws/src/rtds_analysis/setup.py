"""ament_python package definition of rtds_analysis."""

from setuptools import find_packages, setup

PACKAGE_NAME = "rtds_analysis"

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="rtds developers",
    maintainer_email="rtds@example.org",
    description="Recording (rosbag2 via rosbags) and analysis of rtds runs.",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "recorder_node = rtds_analysis.recorder_node:main",
        "analysis_node = rtds_analysis.analysis_node:main",
        "rtds_bag_recover = rtds_analysis.bag:recover_main",
        "rtds_analyze = rtds_analysis.analyze:main",
    ]},
)
