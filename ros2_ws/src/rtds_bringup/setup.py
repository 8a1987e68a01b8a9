"""ament_python package definition of rtds_bringup (presets now; launch and rtds_experiment later)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = "rtds_bringup"

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
        ("share/" + PACKAGE_NAME + "/config", glob("config/*.yaml") + glob("config/*.xml")),
        ("share/" + PACKAGE_NAME + "/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="rtds developers",
    maintainer_email="rtds@example.org",
    description="Parameter presets for rtds experiments.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["rtds_experiment = rtds_bringup.cli:main",
                                      "rtds_reproduce = rtds_bringup.reproduce:main"]},
)
