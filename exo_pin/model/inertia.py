"""Spatial inertias of the leg's links, as the generated URDF and the parameters define them.

Both :mod:`exo_pin.model.urdf_gen` (the URDF's ``<inertial>`` tags) and
:meth:`exo_pin.model.parameters.LegParameters.dynamic_parameters` use these, so the two agree and
neither imports the other.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def com_inertia_tensor(inertia: float) -> np.ndarray:
    """3x3 inertia about the centre of mass for a planar inertia ``inertia`` about the flexion axis.

    The segment is taken axially symmetric: ``Ixx = Iyy = inertia`` (the flexion axis is ``y``) and
    ``Izz = inertia / 10`` about its long axis, which the planar dynamics never see but which keeps
    the tensor physically consistent (triangle inequalities hold).

    Args:
        inertia: Planar inertia about the centre of mass [kg m^2].
    """
    return np.diag([inertia, inertia, inertia / 10.0])


def link_inertia(mass: float, com: float, inertia: float, length: float) -> pin.Inertia:
    """Spatial inertia of a link along ``-z`` in its joint frame (``length`` only documents it).

    Args:
        mass: Link mass [kg].
        com: Distance of the centre of mass from the joint, along the link [m].
        inertia: Planar inertia about the centre of mass [kg m^2].
        length: Link length [m] (unused: the inertia does not depend on it).
    """
    del length
    return pin.Inertia(mass, np.array([0.0, 0.0, -com]), com_inertia_tensor(inertia))
