"""Files: reading meshes and scenes into a ``Scene``, glTF documents, images, and committing outputs."""
