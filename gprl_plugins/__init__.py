"""Example plugin package: how a third party adds a world model, an operator and a primitive set.

Nothing here is imported by gprl itself; the entry points in ``setup.cfg`` make gprl find
these objects by name, exactly as an installed third-party package's entry points would:

* ``gprl.models.make("linear")``: :class:`gprl_plugins.linear.LinearWorldModel`;
* ``GPRL(operators={"mutation": "multi-scale-constant-mutation"})``:
  :class:`gprl_plugins.mutation.MultiScaleConstantMutation`;
* ``GPRL(primitives="trigonometric")``:
  :func:`gprl_plugins.trigonometric.trigonometric_primitive_set`.

Every module imports only gprl's public API (``gprl``, ``gprl.models``, ``gprl.gp``,
``gprl.envs``). The guide is ``docs/plugins.md``.
"""
