"""3-D objects made of rigidly joined planes (Forsyth et al. §V).

An object's planes carry labels (conic models recognised per plane) or
circles; its *Euclidean invariants* (angle between planes, centre distance
over radius, plane separation, ...) do not change with its pose and index
it in the model base.

- :mod:`.geometry`: the Euclidean invariants of two planes (and the circles
  on them) from their normals and centres, with degenerate configurations
  named instead of given a number.
- :mod:`.model_file`: object model files (``kind: object``), the faces of
  an object in its frame and their pair invariants.
- :mod:`.euclidean`: the invariants measured in one calibrated view, each
  with its first-order sigma and its change per focal-length error.
- :mod:`.recognition`: the objects of one frame (:func:`recognize_objects`),
  from :mod:`.label_objects` (pairs of recognised labels) and
  :mod:`.circle_objects` (pairs of ellipses that are circles), accepted by
  :mod:`.acceptance`, posed by :mod:`.frames`.
"""
