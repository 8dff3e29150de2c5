"""Surface textures where the paper's stereo camera found them: printed or grained objects only.

Stereo matching needs texture; the paper's Bumblebee2 saw only some edges of a plain bowl and
none of the tabletop (Figure 3). So boxes, blocks, cans, staplers, hammers and markers get a
procedural multi-scale grey noise texture (tinted by their colour), while plates, bowls, cups, the
table and the rest stay plain. Call `apply_textures(spec, scene)` on a world's MjSpec before
compiling it.
"""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter

from stair_grasp.simulator.scenes import Scene

#: Object classes whose surfaces carry texture (labels, print, wood grain).
TEXTURED_CLASSES = ("box", "block", "can", "stapler", "hammer", "marker")
TEXTURE_SIZE = 128  # texels per cube face side
#: Texture repeats per metre of object surface (texuniform): ~6 mm blobs at the finest scale.
TEXTURE_REPEAT = 8.0


def noise_texture(rng: np.random.Generator, size: int) -> np.ndarray:
    """Six cube faces (6*size, size, 3) of grey uint8 band-pass noise (the geom's rgba tints it)."""
    white = rng.standard_normal((6 * size, size))
    noise = np.sum([gaussian_filter(white, s, mode="wrap") * s for s in (1.0, 2.0, 4.0)], axis=0)
    noise = (noise - noise.mean()) / (noise.std() + 1e-9)
    shade = np.clip(0.6 + 0.3 * noise, 0.05, 1.0) * 255.0
    return np.repeat(shade[..., None], 3, axis=2).astype(np.uint8)


def apply_textures(spec: mujoco.MjSpec, scene: Scene, seed: int = 0) -> list[str]:
    """Give the geoms of the scene's textured objects a noise material; return their body names.

    Geoms are found by the simulator's naming (`<body>_g<i>`); the texture is drawn from `seed`
    and the object's name, so a scene renders the same every time.
    """
    textured: list[str] = []
    for p in scene.objects:
        if p.obj.class_name not in TEXTURED_CLASSES:
            continue
        rng = np.random.default_rng([seed, *p.obj.name.encode()])
        tex_name, mat_name = f"{p.body_name}_tex", f"{p.body_name}_mat"
        image = noise_texture(rng, TEXTURE_SIZE)
        tex = spec.add_texture(
            name=tex_name,
            type=mujoco.mjtTexture.mjTEXTURE_CUBE,
            width=TEXTURE_SIZE,
            height=6 * TEXTURE_SIZE,
            nchannel=3,
        )
        tex.data = image.tobytes()
        spec.add_material(
            name=mat_name,
            textures=["", tex_name],  # index mjTEXROLE_RGB
            texuniform=True,
            texrepeat=[TEXTURE_REPEAT, TEXTURE_REPEAT],
        )
        prefix = f"{p.body_name}_g"
        for g in spec.geoms:
            if g.name.startswith(prefix):
                g.material = mat_name
        textured.append(p.body_name)
    return textured
