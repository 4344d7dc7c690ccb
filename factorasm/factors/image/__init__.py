"""The image factor (the paper's Sec. V-B, "Image features", after Jones et al., WACV 2019): a
hypothesised assembly is rendered at object poses consistent with it and registered to the RGB-D
frame. :mod:`.camera` is the RGB-D camera's geometry, :mod:`.bricks` the factor's own shape model
of the bricks, :mod:`.raycast` the exact renderer that checks the fast one."""

from factorasm.factors.image.bricks import BrickShape, ImageGeometryError, brick_shapes
from factorasm.factors.image.camera import ImageCamera
from factorasm.factors.image.raycast import RayHits, Rendering, cast_rays, render

__all__ = ["BrickShape", "ImageCamera", "ImageGeometryError", "RayHits", "Rendering", "brick_shapes", "cast_rays",
           "render"]
