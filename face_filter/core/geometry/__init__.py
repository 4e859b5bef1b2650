"""Geometry shared by the filters: SO(3) and quaternions (``rotations``), the rigid head and its
projection (``rigid_head``), and REP-155 face and gaze frames (``rep155``)."""
