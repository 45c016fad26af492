from setuptools import find_packages, setup

package_name = "act_sim_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="ACT evaluation harness team",
    maintainer_email="harness@example.com",
    description="MuJoCo simulation of the ALOHA Transfer Cube and Bimanual Insertion tasks as a lockstep ROS 2 node, plus the scripted demonstration generator.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim = act_sim_node.node:main",
            "act-sim = act_sim_node.cli:main",
        ],
    },
)
