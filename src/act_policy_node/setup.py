from setuptools import find_packages, setup

package_name = "act_policy_node"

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
    description="ACT policies with or without the CVAE encoder: model, training, latent probes, and a ROS 2 node serving a checkpoint.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "act-policy = act_policy_node.cli:main",
            "policy = act_policy_node.node:main",
            "scripted_policy = act_policy_node.scripted_node:main",
        ],
    },
)
