"""Where the samples are: vertices, or the texels of UV layouts (chosen or generated), by rasterising."""
