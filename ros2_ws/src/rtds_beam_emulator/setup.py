"""ament_python package definition of rtds_beam_emulator."""

from setuptools import find_packages, setup

PACKAGE_NAME = "rtds_beam_emulator"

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
    description="The physical substructure: emulated beam (single mode or FE), or a lab's driver.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["beam_node = rtds_beam_emulator.beam_node:main"]},
)
