"""What every node of the graph shares.

* :mod:`.node`: the one node ``main`` (:func:`run_node`), SIGINT/SIGTERM handling
  (:class:`ShutdownSignals`), the executor choice (:func:`make_executor`);
* :mod:`.params`: ranged, read-only parameter declaration (:func:`declare`) and
  :class:`ParameterError`, the one error of a bad parameter;
* :mod:`.diagnostics`: REP 107 levels and builders of DiagnosticStatus and DiagnosticArray;
* :mod:`.qos`: the QoS profiles (REP 2003: sensor data best effort; latched = transient local);
* :mod:`.stamps`: sim-time stamps from and to seconds.
"""
