"""General Control of the Kamanbare robot.

ROS-free modules: ``matsuoka`` (the oscillator equations), ``network`` (the paper's 8-neuron CPG,
presets and gaits), ``analysis`` (period, amplitude, phase lags, transient), ``theory`` (Matsuoka's
closed-form approximations), ``legs`` (CPG state to joint references), ``climbing`` and ``mounting``;
the joint names, geometry and kinematics are kamanbare_description's. ``general_control_node`` is
the ROS 2 node; ``cli`` is kamanbare-cpg.
"""
