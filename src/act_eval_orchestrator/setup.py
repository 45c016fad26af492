from setuptools import find_packages, setup

package_name = "act_eval_orchestrator"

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
    description="Replays shared pose suites across ACT policy variants and seeds, records MCAP episodes, scores and compares them.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "act-eval = act_eval_orchestrator.cli:main",
        ],
    },
)
