"""What is built on the bake: the command line, batches (local or Dask), previews, the accuracy study."""
