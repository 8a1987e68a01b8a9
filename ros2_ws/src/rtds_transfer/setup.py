"""ament_python package definition of rtds_transfer."""

from setuptools import find_packages, setup

PACKAGE_NAME = "rtds_transfer"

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
    description="The transfer system: delays the interface command (delay line of rtds_core).",
    license="Apache-2.0",
    entry_points={"console_scripts": ["transfer_node = rtds_transfer.transfer_node:main"]},
)
