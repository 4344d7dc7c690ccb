"""The image factor (the paper's Sec. V-B, "Image features", after Jones et al., WACV 2019): a
hypothesised assembly is rendered at object poses consistent with it and registered to the RGB-D
frame. :mod:`.camera` is the RGB-D camera's geometry, :mod:`.bricks` the factor's own shape model
of the bricks, :mod:`.raycast` the exact renderer that checks the fast one (:mod:`.splats`),
:mod:`.skin`, :mod:`.table` and :mod:`.views` a frame's masks and features, :mod:`.templates`
and :mod:`.anchors` what is registered and where the search starts, :mod:`.registration` the
score and the search, :mod:`.scenes` a video's scores for every candidate state, and
:mod:`.factor` the ``template_registration`` factor over those cached scores."""

from factorasm.factors.image.bricks import BrickShape, ImageGeometryError, brick_shapes
from factorasm.factors.image.camera import ImageCamera
from factorasm.factors.image.raycast import RayHits, Rendering, cast_rays, render

__all__ = ["BrickShape", "ImageCamera", "ImageGeometryError", "RayHits", "Rendering", "brick_shapes", "cast_rays",
           "render"]
