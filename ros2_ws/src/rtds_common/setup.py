"""ament_python package definition of rtds_common (ROS plumbing shared by the rtds nodes)."""

from setuptools import find_packages, setup

PACKAGE_NAME = "rtds_common"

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
    description="ROS 2 plumbing shared by the rtds nodes.",
    license="Apache-2.0",
)
