"""Build of the optional C extensions; the metadata is in pyproject.toml.

Both are optional: without a compiler the install goes on and the pure-Python code they
transcribe runs instead (as it does, with them built, under SANDBOX_PURE_PYTHON=1).
- `sandbox.safety._kernel`: the safety layer's tick (sandbox/safety/kernel.py, PyKernel).
- `sandbox.follower._kernel`: the follower's kinematics, dynamics and joint PD
  (sandbox/follower/kernel.py).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "sandbox.safety._kernel",
            ["sandbox/safety/_kernel.c"],
            depends=["sandbox/_floats.h"],
            optional=True,
            extra_compile_args=["-O2"],
        ),
        Extension(
            "sandbox.follower._kernel",
            ["sandbox/follower/_kernel.c"],
            depends=["sandbox/_floats.h"],
            optional=True,
            # -O3: the dynamics' 3-vector arithmetic runs in half the time of -O2's (same
            # floats: no fast-math, no contraction, _floats.h)
            extra_compile_args=["-O3"],
        ),
    ]
)
