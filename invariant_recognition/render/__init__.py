"""Synthetic scenes with exact ground truth (core: numpy and OpenCV only).

What a calibrated pinhole camera (:class:`~invariant_recognition.camera.Intrinsics`)
sees of planar cards carrying conics and other curves, and of 3-D objects
made of rigidly joined cards, over textured clutter — with the exact pose,
homography, image conics and visibility of everything drawn.

Modules: :mod:`.pose` (rigid poses, slant/tilt), :mod:`.shapes` (what is
printed on a card), :mod:`.cards` (cards, 3-D objects), :mod:`.catalogue`
(the named labels, gaskets and objects, and their models), :mod:`.layouts`
(labels of rings, nested rings and disks), :mod:`.background`,
:mod:`.lighting` (brightness ramps, highlights), :mod:`.raster` (image
formation, motion blur, JPEG), :mod:`.trajectory` (random views, camera
paths), :mod:`.ground_truth`, :mod:`.scene` (rendering a frame),
:mod:`.scene_classes` (named kinds of scene for benchmarks).
"""

from .background import BACKGROUNDS, ClutterBackground, TextureBackground, UniformBackground, make_background
from .cards import Card, Face, RigidObject
from .catalogue import (
    CIRCLES_EQ_NAMES,
    GASKET_NAMES,
    GLASS_NAMES,
    LABEL_NAMES,
    LAYOUT_NAMES,
    MODEL_BASE_15,
    MODEL_BASE_LAYOUTS,
    OBJECT_NAMES,
    WEDGE_NAMES,
    catalogue_cards,
    catalogue_item,
    catalogue_names,
    model_specs,
    object_spec,
)
from .ground_truth import CardTruth, ConicTruth, FrameTruth, ObjectTruth, PoseTruth
from .camera_pose import Pose, plane_angles, plane_homography, pose_from_plane_angles
from .lighting import Highlight, Lighting
from .raster import ENCODINGS
from .scene import (
    Placement,
    RenderedFrame,
    RenderSettings,
    frame_stamp_ns,
    render_frame,
    still_placements,
    still_scenes,
    trajectory_scenes,
)
from .scene_classes import SCENE_CLASSES, SCENE_INTRINSICS, SceneClass, scene_class
from .trajectory import fly_by, look_at, orbit, random_view

__all__ = [
    "BACKGROUNDS", "ClutterBackground", "TextureBackground", "UniformBackground", "make_background",
    "Card", "Face", "RigidObject",
    "GASKET_NAMES", "LABEL_NAMES", "LAYOUT_NAMES", "MODEL_BASE_15", "MODEL_BASE_LAYOUTS", "OBJECT_NAMES",
    "WEDGE_NAMES", "CIRCLES_EQ_NAMES", "GLASS_NAMES",
    "catalogue_cards", "catalogue_item", "catalogue_names", "model_specs", "object_spec",
    "CardTruth", "ConicTruth", "FrameTruth", "ObjectTruth", "PoseTruth",
    "Pose", "plane_angles", "plane_homography", "pose_from_plane_angles",
    "Highlight", "Lighting",
    "ENCODINGS",
    "Placement", "RenderedFrame", "RenderSettings", "frame_stamp_ns", "render_frame", "still_placements", "still_scenes",
    "trajectory_scenes",
    "SCENE_CLASSES", "SCENE_INTRINSICS", "SceneClass", "scene_class",
    "fly_by", "look_at", "orbit", "random_view",
]
