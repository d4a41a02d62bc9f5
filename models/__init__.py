"""Packaged data of afpsim: the machine file, the default scene and mandrel mesh.

Installed as ``afpsim.models``. This file makes it a regular package, so
``importlib.resources.files("afpsim.models")`` is a real folder in a wheel
install (a namespace package gives a ``MultiplexedPath`` that is not a path).
"""
