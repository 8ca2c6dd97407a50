"""ament_python build of invariant_recognition (works with colcon and with pip).

The conic-fit, pose-refinement, edge-probe, curve-linking, sub-pixel-edgel, facing-band and match-grouping kernels (``invariant_recognition/_kernels/``)
are C++ extensions built here with pybind11, so ``pip install`` and ``colcon build``
both compile them; portable optimisation flags only (the build may run on
another machine than the one that uses it).
"""

from glob import glob

from pybind11.setup_helpers import Pybind11Extension, build_ext
from setuptools import find_packages, setup

PACKAGE = "invariant_recognition"

#: Executables that ``ros2 run invariant_recognition <name>`` finds.
CONSOLE_SCRIPTS = [
    "invariant-recognition = invariant_recognition.cli:main",
    "conic_detector = invariant_recognition.nodes.conic_detector:main",
    "invariant_descriptor = invariant_recognition.nodes.invariant_descriptor:main",
    "model_base = invariant_recognition.nodes.model_base:main",
    "recognizer = invariant_recognition.nodes.recognizer:main",
    "pipeline = invariant_recognition.nodes.pipeline:main",
    "shape_acquisition = invariant_recognition.nodes.shape_acquisition:main",
    "point_recognizer = invariant_recognition.nodes.point_recognizer:main",
]

KERNELS = [
    Pybind11Extension(
        f"{PACKAGE}._conic_kernel",
        [f"{PACKAGE}/_kernels/conic_fits.cpp"],
        cxx_std=17,
        extra_compile_args=["-O3"],
    ),
    Pybind11Extension(
        f"{PACKAGE}._pose_kernel",
        [f"{PACKAGE}/_kernels/pose_refine.cpp"],
        cxx_std=17,
        extra_compile_args=["-O3"],
    ),
    Pybind11Extension(
        f"{PACKAGE}._edge_kernel",
        [f"{PACKAGE}/_kernels/edge_support.cpp"],
        cxx_std=17,
        extra_compile_args=["-O3"],
    ),
    Pybind11Extension(
        f"{PACKAGE}._curve_kernel",
        [f"{PACKAGE}/_kernels/curve_links.cpp"],
        cxx_std=17,
        extra_compile_args=["-O3"],
    ),
    Pybind11Extension(
        f"{PACKAGE}._subpixel_kernel",
        [f"{PACKAGE}/_kernels/subpixel_edgels.cpp"],
        cxx_std=17,
        # Contraction into fused multiply-adds would round differently from the numpy reference.
        extra_compile_args=["-O3", "-ffp-contract=off"],
    ),
    Pybind11Extension(
        f"{PACKAGE}._band_kernel",
        [f"{PACKAGE}/_kernels/facing_bands.cpp"],
        cxx_std=17,
        extra_compile_args=["-O3", "-ffp-contract=off"],
    ),
    Pybind11Extension(
        f"{PACKAGE}._group_kernel",
        [f"{PACKAGE}/_kernels/match_groups.cpp"],
        cxx_std=17,
        extra_compile_args=["-O3"],
    ),
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*", "msg_adapters", "msg_adapters.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/bags", sorted(glob("bags/*.mcap") + glob("bags/*.json") + glob("bags/README.md"))),
        (f"share/{PACKAGE}/bags/models", sorted(glob("bags/models/*.yaml"))),
        (f"share/{PACKAGE}/config", sorted(glob(f"{PACKAGE}/config/*.xml") + glob("config/*.yaml"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.xml"))),
    ],
    package_data={PACKAGE: ["config/*.xml"]},
    ext_modules=KERNELS,
    cmdclass={"build_ext": build_ext},
    install_requires=["setuptools"],
    # colcon test runs pytest when the package declares it as its test dependency.
    extras_require={"test": ["pytest"]},
    zip_safe=False,
    maintainer="invariant_recognition maintainers",
    maintainer_email="maintainers@invariant-recognition.dev",
    description="Object recognition and plane pose from invariant descriptors of conics and point sets.",
    license="Apache-2.0",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
