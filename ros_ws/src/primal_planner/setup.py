from glob import glob

from setuptools import find_packages, setup

package_name = "primal_planner"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # Globbed so parameter files install as soon as they are added.
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml"))),
    ],
    install_requires=["setuptools"],
    # colcon test runs test/ with pytest when setup.py names it.
    extras_require={"test": ["pytest"]},
    zip_safe=True,
    maintainer="primal fleet developers",
    maintainer_email="primal-fleet@example.org",
    description="PRIMAL fleet planning nodes: the learned policy per robot or batched, and the rescue planner (LaCAM).",
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "planner_node = primal_planner.planner_node:main",
            "planner_container = primal_planner.planner_container:main",
            "fleet_planner_node = primal_planner.fleet_planner_node:main",
            "rescue_planner = primal_planner.rescue_node:main",
        ]
    },
)
