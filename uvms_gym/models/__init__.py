"""The UVMS models, one subsystem per module.

* :mod:`.casadi_model`: symbolic kinematics and statics (inside the NLP).
* :mod:`.pinocchio_model`: numeric kinematics and statics (verification).
* MuJoCo (dynamics and images):

  * :mod:`.mujoco_build`: the MjSpec from a spec (bodies, actuators, visuals, scene, cameras) and its compilation;
  * :mod:`.hydrodynamics`: buoyancy at every CB, damping relative to the current, added mass;
  * :mod:`.mujoco_model`: :class:`~.mujoco_model.MujocoModel`, the queries and the stepping;
  * :mod:`.rendering`: :class:`~.rendering.Renderer`, the one offscreen renderer with a camera configuration.

Nothing is imported here, so that importing one model does not load the others' libraries.
"""
