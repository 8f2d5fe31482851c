"""The true plant: MuJoCo's rigid body (:mod:`~quadsim.plant.physics`) and the effects that make it
truer than the paper's model, each a component at one hook: motors and delay
(:mod:`~quadsim.plant.motor`, :mod:`~quadsim.plant.actuators`), air (:mod:`~quadsim.plant.air`,
:mod:`~quadsim.plant.dryden`), and the ``[plant]`` settings that choose them
(:mod:`~quadsim.plant.settings`)."""
