"""ament_python package definition of rtds_msd_model."""

from setuptools import find_packages, setup

PACKAGE_NAME = "rtds_msd_model"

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
    description="The numerical substructure: the MSD stepper of rtds_core behind ROS topics.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["msd_node = rtds_msd_model.msd_node:main"]},
)
