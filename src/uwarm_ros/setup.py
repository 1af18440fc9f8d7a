from setuptools import find_packages, setup

package_name = "uwarm_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["fastdds_discovery.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="uwarm developers",
    maintainer_email="uwarm@example.com",
    description=(
        "ROS runtime helpers of the uwarm nodes: rclpy init and middleware environment, Q"
        "oS, run_node, the control thread, diagnostics, the engagement services."
    ),
    license="Apache-2.0",
)
