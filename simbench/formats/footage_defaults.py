"""What `simbench import` assumes unless told, and the keypoint files it reads (simbench.formats.footage).

A module of its own, with no imports, so that the CLI's parser shows these defaults and choices
without loading OpenCV and the numeric stack the import itself needs.
"""

DEFAULT_FOVY_DEG = 45.0
DEFAULT_CAMERA_HEIGHT_M = 1.2
DEFAULT_FPS = 25.0            # for an image folder (a video states its own)
DEFAULT_BODY_MODEL = "body30"
KEYPOINT_FORMATS = ("coco", "openpose", "csv")
