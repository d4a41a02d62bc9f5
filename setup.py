"""The package list, found rather than written out: every package under afpsim/, and models/ as afpsim.models.

Everything else about the build is in pyproject.toml; a setuptools ``find`` there cannot name a
folder (models/) as a package with another name, so the list is made here.
"""

from setuptools import find_packages, setup

setup(packages=[*find_packages(include=["afpsim", "afpsim.*"]), "afpsim.models"])
