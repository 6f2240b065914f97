"""The camera's look of a simulator's bodies: a world's materials as textured meshes, else flat colours.

One :class:`Visuals` per PyBullet client: it loads each material's texture once in that client
and makes the visual shapes of the floor and of the boxes (meshes from :mod:`core.sim.meshes`
with the material's atlas, see ``worlds/textures/materials.toml``). A material that has no
texture, or whose texture will not load, leaves the shape in its flat colour.
"""

from __future__ import annotations

from core.sim.quiet import quiet_fds

with quiet_fds():
    import pybullet as p

from core.world import Box, World

FLOOR_RGBA = [0.72, 0.68, 0.6, 1.0]  # the floor slab's colour where no floor material is set


class Visuals:
    """Visual shapes for the bodies of one client, textured with the world's materials."""

    def __init__(self, client: int, world: World) -> None:
        self.client = client
        self.world = world
        self._textures: dict[str, int] = {}

    def texture(self, name: str) -> int | None:
        """The client's texture id of a material (loaded once per client), None if it will not load."""
        if name not in self._textures:
            from core.sim.textures import material

            self._textures[name] = p.loadTexture(str(material(name).texture_file), physicsClientId=self.client)
        tex = self._textures[name]
        return tex if tex >= 0 else None

    def floor(self) -> tuple[int, int | None]:
        """The floor's visual shape (a textured mesh with the world's floor material, else a slab) and texture."""
        cid, world = self.client, self.world
        x0, x1, y0, y1 = world.x_min - 1, world.x_max + 1, world.y_min - 1, world.y_max + 1
        name = world.material("floor")
        texture = self.texture(name) if name else None
        if name and texture is not None:
            from core.sim.meshes import floor_obj, obj_file
            from core.sim.textures import material

            mesh = str(obj_file(floor_obj(x0, x1, y0, y1, material(name))))
            return p.createVisualShape(p.GEOM_MESH, fileName=mesh, physicsClientId=cid), texture
        slab = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=[(x1 - x0) / 2, (y1 - y0) / 2, 0.005],
            visualFramePosition=[(x0 + x1) / 2, (y0 + y1) / 2, -0.005],
            rgbaColor=FLOOR_RGBA,
            physicsClientId=cid,
        )
        return slab, None

    def box(self, box: Box) -> tuple[int, int | None]:
        """The visual shape of ``box`` (a textured mesh of its kind's material, else a coloured box) and texture."""
        cid = self.client
        name = self.world.material(box.kind)
        texture = self.texture(name) if name else None
        if name and texture is not None:
            from core.sim.meshes import box_obj, obj_file
            from core.sim.textures import material

            mesh = str(obj_file(box_obj(box, material(name))))
            vis = p.createVisualShape(p.GEOM_MESH, fileName=mesh, rgbaColor=[1, 1, 1, 1], physicsClientId=cid)
            return vis, texture
        half = [box.sx / 2, box.sy / 2, box.sz / 2]
        return p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[*box.color, 1.0], physicsClientId=cid), None


__all__ = ["Visuals"]
