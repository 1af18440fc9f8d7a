from setuptools import find_packages, setup

package_name = "uwarm_lab"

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
    maintainer="uwarm developers",
    maintainer_email="uwarm@example.com",
    description="Offline runs, experiments, tuning and the robustness study on control and the simulator.",
    license="Apache-2.0",
)
