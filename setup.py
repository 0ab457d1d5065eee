"""What pyproject.toml cannot say: the repository's ``configs/`` (the one copy of the
bundled configurations and fault profiles) ships inside the package as
``quadmrac_offboard/configs``, so a wheel or a pipx install finds them
(quadmrac_offboard/common/config.py: ``bundled_dir``)."""

from setuptools import find_packages, setup

setup(
    packages=[
        *find_packages(include=["quadmrac_offboard*", "sim_bridge*"]),
        "quadmrac_offboard.configs",
        "quadmrac_offboard.configs.faults",
        "quadmrac_offboard.configs.sweeps",
    ],
    package_dir={"quadmrac_offboard.configs": "configs"},
    package_data={
        "quadmrac_offboard": ["py.typed"],
        "sim_bridge": ["py.typed"],
        "quadmrac_offboard.configs": ["*.toml"],
        "quadmrac_offboard.configs.faults": ["*.toml"],
        "quadmrac_offboard.configs.sweeps": ["*.toml"],
    },
)
