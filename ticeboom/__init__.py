"""ticeboom: a 3-D discrete element model of river ice booms
(Hopkins & Tuthill 2002) on Taichi."""
import os

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")   # keep stdout clean (JSON output)

from .engine.kinds import BodyKind, EdgeRule, RotationScheme
from .errors import ContactOverflowError, InstabilityError, SceneError, StabilityWarning, TiceboomError
from .model.builder import ContactParams, Numerics, SceneBuilder, SceneData, stability_limit
from .runtime import init
from .version import __version__

__all__ = ["ContactParams", "Numerics", "SceneBuilder", "SceneData", "stability_limit", "BodyKind",
           "EdgeRule", "RotationScheme", "ContactOverflowError", "InstabilityError", "SceneError", "StabilityWarning",
           "TiceboomError", "init", "__version__"]
