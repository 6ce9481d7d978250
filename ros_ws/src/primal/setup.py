from setuptools import find_packages, setup

package_name = "primal"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "pyyaml"],
    zip_safe=True,
    maintainer="primal fleet developers",
    maintainer_email="primal-fleet@example.org",
    description="ROS-free core of PRIMAL fleet (gridworld, planners, policy, training, evaluation).",
    license="BSD-3-Clause",
    entry_points={"console_scripts": ["primal = primal.cli:main"]},
)
