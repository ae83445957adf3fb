"""``tt3d batch``: whole recorded sequences into one HDF5 results file.

frames (what the inputs expand to) -> work (score one frame, in a worker) -> results (the
crash-safe HDF5 file, written by the client only) -> report (CSV, plot, maps) and fuse (one
world-frame map from poses). runner ties them together over a local process pool or a Dask
cluster.
"""
