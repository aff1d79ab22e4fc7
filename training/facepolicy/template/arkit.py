"""The 52 ARKit blendshape names, in the order the project uses everywhere (the order of the
Face Cap head and of three.js' facecap example), and matching of the spellings heads use."""
from __future__ import annotations

import re

ARKIT_NAMES: list[str] = [
    "browInnerUp", "browDown_L", "browDown_R", "browOuterUp_L", "browOuterUp_R",
    "eyeLookUp_L", "eyeLookUp_R", "eyeLookDown_L", "eyeLookDown_R", "eyeLookIn_L", "eyeLookIn_R",
    "eyeLookOut_L", "eyeLookOut_R", "eyeBlink_L", "eyeBlink_R", "eyeSquint_L", "eyeSquint_R",
    "eyeWide_L", "eyeWide_R", "cheekPuff", "cheekSquint_L", "cheekSquint_R", "noseSneer_L",
    "noseSneer_R", "jawOpen", "jawForward", "jawLeft", "jawRight", "mouthFunnel", "mouthPucker",
    "mouthLeft", "mouthRight", "mouthRollUpper", "mouthRollLower", "mouthShrugUpper",
    "mouthShrugLower", "mouthClose", "mouthSmile_L", "mouthSmile_R", "mouthFrown_L", "mouthFrown_R",
    "mouthDimple_L", "mouthDimple_R", "mouthUpperUp_L", "mouthUpperUp_R", "mouthLowerDown_L",
    "mouthLowerDown_R", "mouthPress_L", "mouthPress_R", "mouthStretch_L", "mouthStretch_R", "tongueOut",
]
ARKIT_INDEX: dict[str, int] = {n: i for i, n in enumerate(ARKIT_NAMES)}

# A head without these cannot show speech; the rest may be missing and are then left at zero.
REQUIRED_FOR_SPEECH = ("jawOpen", "mouthClose", "mouthFunnel", "mouthPucker")


def _key(name: str) -> str:
    # 'eyeBlinkLeft', 'eyeBlink_L', 'blendShape1.eyeBlink_L', 'ARKit_EyeBlink_L' -> 'eyeblinkl'
    name = name.rsplit(".", 1)[-1]
    name = re.sub(r"^(arkit|blendshape\d*)[_:]", "", name, flags=re.I)
    name = re.sub(r"Left$", "_L", name)
    name = re.sub(r"Right$", "_R", name)
    return name.replace("_", "").lower()


_BY_KEY = {_key(n): n for n in ARKIT_NAMES}


def canonical_name(name: str) -> str | None:
    """The ARKit name a morph target stands for, or None if it is not an ARKit shape."""
    return _BY_KEY.get(_key(name))
