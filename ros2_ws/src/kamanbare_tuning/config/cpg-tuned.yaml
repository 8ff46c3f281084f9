# Matsuoka CPG parameters found by: kamanbare-tune cpg --period 2.0637 --amplitude 0.3114 --lags 0,0.75,0.5,0.25 --budget 480 --plot docs/figures/tune-cpg.png --out ros2_ws/src/kamanbare_tuning/config/cpg-tuned.yaml
# measured from the paper-like start: period 2.0640 s, amplitude 0.3114, phase lags 0.000, 0.750, 0.500, 0.250, transient 1.609 s
/**:
  ros__parameters:
    tr: 0.241477
    ta: 0.886088
    b: 4.69555
    u0: 0.777977
    w_intra: -1.61059
    w_inter: -1.41791
    gait: walk
