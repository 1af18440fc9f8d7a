from setuptools import find_packages, setup

package_name = "uwarm_virtual"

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
    description="Virtual CiA 402 drives and RS232 box for HIL, on the simulator's plant.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": ["virtual_hw_node = uwarm_virtual.virtual_hw_node:main"],
        # found by name by uwarm_driver.transport (as python-can finds its interfaces)
        "uwarm_driver.transports": ["virtual_canopen = uwarm_virtual.inprocess:VirtualCanopenTransport"],
    },
)
