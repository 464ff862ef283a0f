"""The synthetic driving worlds, rendered and written in the real KITTI layouts and file formats.

Two generators share one renderer: :func:`undemon.synth.writer.generate` writes the small world of a
preset (KITTI raw, KITTI 2015 and odometry trees for tests and the default training run) and
:func:`undemon.synth.writer.generate_kitti` a KITTI-shaped world covering given split lists (the real
drive names, frame numbers, image sizes and calibrations). The ``undemon-synth`` and ``undemon-kitti
world`` commands call them.

Modules, from the scene up:

* :mod:`~undemon.synth.scene`: the procedural street (road, buildings, cars, poles) and the camera path;
* :mod:`~undemon.synth.raycast`: the nearest hit of every ray of a grid;
* :mod:`~undemon.synth.shading`: band-limited textures, materials, light, haze, LiDAR reflectance;
* :mod:`~undemon.synth.rig`: the cameras and LiDAR, their calibration-file entries;
* :mod:`~undemon.synth.drives`: the seeded scene and camera path behind each drive;
* :mod:`~undemon.synth.renderer`: pinhole camera, LiDAR scan, stereo frames and their disparities;
* :mod:`~undemon.synth.planner`: presets and specs, and which drives, frames, lists and jobs they make;
* :mod:`~undemon.synth.writer`: rendering the jobs into the KITTI trees, the manifest, the generators.

Submodules are not imported here, so importing one of them costs only what it uses (none imports torch).
"""
