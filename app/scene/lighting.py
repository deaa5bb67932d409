"""How the scene is lit: viser's default lights, a hemisphere fill, no environment map, and
matte materials on the rover so it needs none.

viser's client lights a scene with an HDR environment map unless told otherwise, and keeps its
canvas at 5 % opacity until that map is decoded and prefiltered on the GPU. With software WebGL
(a machine without a GPU, headless Chromium) that took ~3.5 s of the ~5 s before the rover
showed at all (`archimede bench page`). The environment is off, then; a hemisphere light gives
the fill it gave. The rover's URDF meshes go to viser as glTF without a material, and glTF's
default is fully metallic, which only an environment can light (it would be black): they get a
non-metallic material of their URDF colour instead.
"""

from __future__ import annotations

import trimesh
import viser
import yourdfpy

#: The fill light: sky and ground colours (RGB, 0-255) and its intensity (three.js units; the
#: default directional lights are 3.0 from above and 0.4 from below).
FILL_SKY_COLOUR = (255, 255, 255)
FILL_GROUND_COLOUR = (150, 140, 130)
FILL_INTENSITY = 1.5
#: The rover's surface: glTF roughness (0 mirror, 1 matte) and metalness (0: a plain colour).
ROVER_ROUGHNESS = 0.8
ROVER_METALNESS = 0.0


def light_scene(scene: viser.SceneApi) -> None:
    """No environment map (see the module doc); the default lights and a hemisphere fill."""
    scene.configure_environment_map(hdri=None)
    scene.add_light_hemisphere(
        "/lights/fill", sky_color=FILL_SKY_COLOUR, ground_color=FILL_GROUND_COLOUR, intensity=FILL_INTENSITY
    )


def matte_materials(model: yourdfpy.URDF) -> None:
    """Give each of the model's meshes (in place) a non-metallic glTF material of its own
    colour (the URDF's, which yourdfpy keeps as one colour per face; the first face's is used:
    a URDF visual has one material)."""
    if model.scene is None:
        return
    for mesh in model.scene.geometry.values():
        colour = mesh.visual.face_colors[0] if len(mesh.faces) else (255, 255, 255, 255)
        mesh.visual = trimesh.visual.TextureVisuals(
            material=trimesh.visual.material.PBRMaterial(
                baseColorFactor=colour, metallicFactor=ROVER_METALNESS, roughnessFactor=ROVER_ROUGHNESS
            )
        )
