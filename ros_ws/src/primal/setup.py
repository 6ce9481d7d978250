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
    # Lower bounds at the versions requirements.txt pins (and constraints.txt locks for the pip set-up).
    install_requires=[
        "setuptools",
        "numpy>=2.4",
        "PyYAML>=6.0",
        "torch>=2.13",  # the policy; the CPU wheel is enough
        "safetensors>=0.8",  # model files
        "tqdm>=4.70",  # progress of training and evaluation
        "matplotlib>=3.11",  # training curves and evaluation plots
    ],
    # The Rerun views (primal solve --rerun, the fleet viewer, training curves) import it when asked for.
    extras_require={"rerun": ["rerun-sdk[catalog]>=0.41"], "test": ["pettingzoo>=1.27"]},
    zip_safe=True,
    maintainer="primal fleet developers",
    maintainer_email="primal-fleet@example.org",
    description="ROS-free core of PRIMAL fleet (gridworld, planners, policy, training, evaluation).",
    license="BSD-3-Clause",
    entry_points={"console_scripts": ["primal = primal.cli:main"]},
)
