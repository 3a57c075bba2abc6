"""The machine as a resource: process pools and Dask (`parallel`, `dask_backend`), memory
(`memory`, `heap`), disk space (`disk`) and the numerical platform (`machine`, imported by
`import spl` before NumPy loads, so it imports nothing heavy).
"""
