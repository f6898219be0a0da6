"""The pipeline's version, in a module of its own so the web can name it without importing the
chain (scipy.signal, numba's kernels)."""

# Bumped whenever a change can alter any stored result, so the service knows what to reprocess.
PIPELINE_VERSION = "1.2.0"
