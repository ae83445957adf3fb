"""File-to-file tools, one module per CLI command family: each takes paths and parameter
dataclasses, returns a JSON-ready record and never prints. ``tt3d.cli`` wraps them."""
