"""ament_python build of invariant_recognition (works with colcon and with pip).

The conic-fit, pose-refinement, edge-probe, curve-linking, sub-pixel-edgel, facing-band, match-grouping,
ellipse-coverage, pair-homography and index-lookup kernels (``invariant_recognition/_kernels/``)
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


def _kernel(module: str, source: str, *flags: str) -> Pybind11Extension:
    """The compiled kernel ``PACKAGE.<module>`` built from ``_kernels/<source>``, C++17 at -O3 plus ``flags``."""
    return Pybind11Extension(f"{PACKAGE}.{module}", [f"{PACKAGE}/_kernels/{source}"], cxx_std=17,
                             extra_compile_args=["-O3", *flags])


# -ffp-contract=off: fused multiply-adds would round differently from the numpy reference the kernel must equal.
KERNELS = [
    _kernel("_conic_kernel", "conic_fits.cpp"),
    _kernel("_pose_kernel", "pose_refine.cpp"),
    _kernel("_edge_kernel", "edge_support.cpp"),
    _kernel("_curve_kernel", "curve_links.cpp"),
    _kernel("_subpixel_kernel", "subpixel_edgels.cpp", "-ffp-contract=off"),
    _kernel("_band_kernel", "facing_bands.cpp", "-ffp-contract=off"),
    _kernel("_group_kernel", "match_groups.cpp"),
    _kernel("_coverage_kernel", "ellipse_coverage.cpp", "-ffp-contract=off"),
    _kernel("_homography_kernel", "pair_homographies.cpp"),
    _kernel("_lookup_kernel", "index_lookup.cpp", "-ffp-contract=off"),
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
