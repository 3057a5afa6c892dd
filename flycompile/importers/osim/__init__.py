"""Importing an OpenSim 4.x ``.osim`` model into a flycompile spec (plain data), with lxml only; imports plumbing, spec, model.

The translation OpenSim XML → spec dict (the dict validates against
:class:`flycompile.spec.Spec`) never imports ``opensim``: the numbers are read
from the XML text, and where an element is absent the OpenSim 4.6 default is
used (:mod:`~flycompile.importers.osim.defaults`).  One module per part:

- :mod:`~flycompile.importers.osim.document`: the XML read and checked, typed reads, Sets, socket paths;
- :mod:`~flycompile.importers.osim.units`: ``units=`` parsed, the file's units, the gravity check;
- :mod:`~flycompile.importers.osim.poses`: frame poses, composed exactly where possible;
- :mod:`~flycompile.importers.osim.frames`: components by path; Ground, Bodies, PhysicalOffsetFrames (chained);
- :mod:`~flycompile.importers.osim.joints`: WeldJoint, PinJoint, CustomJoint; Coordinates; locked ones folded away;
- :mod:`~flycompile.importers.osim.tree`: the joint tree's order and the ``keep`` selection;
- :mod:`~flycompile.importers.osim.bodies`, :mod:`~flycompile.importers.osim.meshes`: mass, inertia, Mesh geometry;
- :mod:`~flycompile.importers.osim.muscles`: Millard2012, Thelen2003, DeGrooteFregly2016 with plain PathPoints;
- :mod:`~flycompile.importers.osim.springs`: SpringGeneralizedForce → a DoF's stiffness, spring_ref, damping;
- :mod:`~flycompile.importers.osim.spec_data`: the whole spec (plus markers → landmarks, gravity, credits), checked;
- :mod:`~flycompile.importers.osim.importer`: :func:`import_osim` and :func:`import_osim_to_file`.

Everything else is rejected with an :class:`OsimImportError` naming the file,
line and element, or reported as a warning when it cannot change the
kinematics or the muscles.
"""

from flycompile.importers.osim.defaults import SUPPORTED_JOINTS, SUPPORTED_MUSCLES
from flycompile.importers.osim.errors import OsimImportError
from flycompile.importers.osim.importer import import_osim, import_osim_to_file
from flycompile.importers.osim.meshes import relative_meshes
from flycompile.importers.osim.units import parse_units

__all__ = ["import_osim", "import_osim_to_file", "relative_meshes", "parse_units", "OsimImportError",
           "SUPPORTED_JOINTS", "SUPPORTED_MUSCLES"]
