"""The formats `simbench export` writes, by name (simbench.formats.export describes and writes each).

A module of their own, with no imports, so that the CLI's parser offers them as choices without
loading the numeric stack the exporters need.
"""

FORMATS = ("h36m17", "videopose3d", "coco", "bvh")
