"""Readers of geometry files: LDraw parts (:mod:`.ldraw`) and triangle meshes (:mod:`.meshes`)."""
