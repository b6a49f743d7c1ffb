"""Build the C kernels of the toy integrator (everything else is in pyproject.toml)."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "ese_toolkit.render.toy._toy",
            sources=["ese_toolkit/render/toy/_toy.c"],
            extra_compile_args=["-O3", "-std=c99"],
            libraries=["m"],
        )
    ]
)
