"""Build of the optional C kernel of the safety layer; the metadata is in pyproject.toml.

`sandbox.safety._kernel` is optional: without a compiler the install goes on and the safety
layer runs its pure-Python path (sandbox/safety/layer.py).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "sandbox.safety._kernel",
            ["sandbox/safety/_kernel.c"],
            optional=True,
            extra_compile_args=["-O2"],
        )
    ]
)
