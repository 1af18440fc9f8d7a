from setuptools import find_packages, setup

package_name = "uwarm_driver"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["config/fha_c.eds"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="uwarm developers",
    maintainer_email="uwarm@example.com",
    description="Driver for the FHA-C actuators of the pool rig over CANopen (CiA 402) or RS232.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["driver_node = uwarm_driver.driver_node:main"]},
)
