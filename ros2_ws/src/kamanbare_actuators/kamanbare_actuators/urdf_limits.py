"""Joint limits of the 16 channels from a URDF document (ROS-free)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from kamanbare_description.names import CHANNELS


def channel_limits(urdf_xml: str):
    """Return (lower, upper) arrays in CHANNELS order; ValueError naming what is missing."""
    try:
        root = ET.fromstring(urdf_xml)
    except ET.ParseError as exc:
        raise ValueError(f'robot description is not valid XML: {exc}') from None
    found = {}
    for joint in root.iter('joint'):
        name = joint.get('name')
        limit = joint.find('limit')
        if name in CHANNELS and limit is not None:
            found[name] = (float(limit.get('lower', 'nan')), float(limit.get('upper', 'nan')))
    missing = [c for c in CHANNELS if c not in found]
    if missing:
        raise ValueError(f'robot description lacks limits for {", ".join(missing)}')
    lower = np.array([found[c][0] for c in CHANNELS])
    upper = np.array([found[c][1] for c in CHANNELS])
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower < upper)):
        raise ValueError('robot description has invalid joint limits (need finite lower < upper)')
    return lower, upper
