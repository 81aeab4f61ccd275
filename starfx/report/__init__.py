"""Reports over runs: A/B comparison of pipelines, manifest inspection, the graph, contact sheets.

Application-level code like the command line: it reads manifests and cache entries through the
engine and writes its own files (pages, sheets, copied previews) into the output folder.
"""
