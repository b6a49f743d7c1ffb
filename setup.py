"""Build the C kernels: the toy integrator, the EXR reader, and the analysis' and bias gate's one kernel module (everything else is in pyproject.toml)."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "ese_toolkit.render.toy._toy",
            sources=["ese_toolkit/render/toy/_toy.c"],
            extra_compile_args=["-O3", "-std=c99"],
            libraries=["m"],
        ),
        Extension(
            "ese_toolkit.analysis._kernels",
            sources=["ese_toolkit/analysis/_kernels.c", "ese_toolkit/analysis/_moments.c"],
            depends=["ese_toolkit/analysis/_moments.h"],
            extra_compile_args=["-O3", "-std=c99", "-ffp-contract=off"],
        ),
        Extension(
            "ese_toolkit.io._exr",
            sources=["ese_toolkit/io/_exr.c"],
            extra_compile_args=["-O3", "-std=c99"],
        ),
    ]
)
