"""Batch bakes of folders: discover -> plan (settings, outputs, content keys) -> run -> manifest.

Every file is an independent job.  Jobs run in this process (``workers=1``),
in worker processes (``workers>1``), or as tasks on a Dask cluster
(``scheduler``).  A manifest in the output folder records, per input, the
content key of its last successful bake (input bytes, companion files,
settings, aobake version) and the hash of each output, so a rerun skips what
is unchanged and an interrupted batch resumes.  Outputs are committed
atomically by the bake itself (or, from a cluster, by this process), and the
manifest is rewritten atomically after every finished file.
"""


from aobake.tools.batch.manifest import Manifest, file_hash, remove_stale_temporaries
from aobake.tools.batch.plan import (CONFIG_NAME, MANIFEST_NAME, SUPPORTED, TEMP_PATTERN, BatchEvents, Job, Outcome,
                                     companions, content_key, discover, estimate_bytes, folder_layers, glob_regex,
                                     plan)
from aobake.tools.batch.run import BatchResult, payload_of, run_batch, run_job, run_job_remote

__all__ = ["BatchEvents", "BatchResult", "CONFIG_NAME", "Job", "MANIFEST_NAME", "Manifest", "Outcome", "SUPPORTED",
           "TEMP_PATTERN", "companions", "content_key", "discover", "estimate_bytes", "file_hash", "folder_layers",
           "glob_regex", "payload_of", "plan", "remove_stale_temporaries", "run_batch", "run_job", "run_job_remote"]
