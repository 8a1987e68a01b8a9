"""ament_python package definition of rtds_core (no ROS imports inside the package)."""

from setuptools import find_packages, setup

PACKAGE_NAME = "rtds_core"

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE_NAME: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="rtds developers",
    maintainer_email="rtds@example.org",
    description="ROS-free physics and stability core of rtds.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "rtds_theory = rtds_core.cli:main",
        ],
    },
)
