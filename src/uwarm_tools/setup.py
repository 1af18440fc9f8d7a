from glob import glob

from setuptools import find_packages, setup

package_name = "uwarm_tools"

# The workspace's config/ (params files, scenarios, profiles) ships inside this package's
# share/ so an installed workspace (colcon build, ros2 launch) finds it without the sources.
config_files = [
    (f"share/{package_name}/{d}", sorted(glob(f"../../{d}/*.yaml")))
    for d in ("config", "config/scenarios", "config/profiles")
] + [(f"share/{package_name}/config/dds", sorted(glob("../../config/dds/*.xml"))),
      (f"share/{package_name}/config/foxglove", sorted(glob("../../config/foxglove/*.json")))]

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", sorted(glob("launch/*.py"))),
        *config_files,
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="uwarm developers",
    maintainer_email="uwarm@example.com",
    description="The uwarm command, the MCAP recorder and run reports.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder_node = uwarm_tools.recorder_node:main",
            "live_node = uwarm_tools.live_node:main",
            "uwarm = uwarm_tools.cli:main",
        ]
    },
)
