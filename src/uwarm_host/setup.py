from setuptools import find_packages, setup

package_name = "uwarm_host"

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
    description="driver_node with the control loop composed into its cycle: the host above driver and control.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["driver_node = uwarm_host.driver_node:main"]},
)
