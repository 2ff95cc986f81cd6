# Paper 002 (NLPID for Leonard), Tables 3 and 4 as a Monte Carlo campaign: NLPID, NLPD and
# PD in the paper's three scenarios, several seeds, the 60 s mission, RMSE over the whole
# mission (as auv reproduce 002). The scenario names are the built-in ones of auv
# reproduce 002: nominal (nothing more), parametric (../paper002_parametric.yaml) and
# payload (../paper002_payload.yaml), each on top of the base file. Paths are relative to
# this file. Not a ROS parameter file.
#   auv campaign config/campaigns/paper002.yaml
#   auv campaign config/campaigns/paper002.yaml --seeds 0-9 --bags bags/paper002 --json out.json
campaign:
  name: paper002
  duration_s: 60.0
  skip_s: 0.0
  seeds: 0-4
  params_files: [../leonard.yaml]
  controllers: [nlpid, nlpd, pd]
  scenarios: [nominal, parametric, payload]
  metrics: [depth.rmse_m, yaw.rmse_deg, effort.force_z.l2_n2s, saturation.fraction]
