"""perception: sensor frames (ToF depth and amplitude, a rectified stereo pair) to one fused
cloud in `base`, the table plane and each camera's registered view (the Scene message).

Modules: inputs (frames from the bus, checked and time-aligned), recording (recorded directories:
write and replay), tof and stereo (depth per camera), geometry, fusion (crop, outliers, RANSAC
table plane), pipeline (timed stages), capture (scenes as bundles, the file formats of
`stair_grasp.common.scene_files`), service, cli (`capture`), settings, errors. The voxel grid,
the ToF image and the file formats live in `stair_grasp.common`, shared with the planner.
"""
