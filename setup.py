"""pip install for use without ROS; colcon builds the same sources through CMakeLists.txt."""

from setuptools import find_packages, setup

setup(
    name="vidpred_ros",
    version="0.1.0",
    description="Action-conditioned video prediction (CDNA, DNA, STP; Finn et al. 2016) for ROS 2 robots",
    license="Apache-2.0",
    python_requires=">=3.10,<3.13",
    packages=find_packages(include=["vidpred_ros", "vidpred_ros.*"]),
    install_requires=[
        # torch first from the local CPU wheel (see README); any 2.x from 2.1 works.
        "torch>=2.1",
        "numpy>=1.26,<3",  # ROS 2 Jazzy ships NumPy 1.26
        "safetensors>=0.4",
        "pillow>=9.4",
        "pybullet>=3.2.5",
        "rosbags>=0.10",
        "tqdm>=4.60",
        "tfrecord>=1.14",
        "pyyaml>=6",
        "tensorboard>=2.10",
        "matplotlib>=3.6",
        "imageio>=2.20",
        "imageio-ffmpeg>=0.4",  # ships its own ffmpeg binary, for vidpred predict --out FILE.mp4
    ],
    extras_require={"test": ["pytest>=7", "scikit-image>=0.19"]},
    entry_points={"console_scripts": ["vidpred=vidpred_ros.cli:main"]},
)
