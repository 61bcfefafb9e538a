# An overlay (fts-sim --params, fts-bringup --params) for a flight scenario such as
# flight_blade_damage: a hover at [0, 0, 1.5] m whose rotor 2 loses half its blade (Delta H / H
# 0.5) at 5 s. No controller holds it: the vehicle falls and crashes into the floor of its world
# (docs/world.md) about 0.7 s later. Issue 25's falling vehicle:
#
#   fts-sim flight_blade_damage --controller all --params params/world_lab_f450.yaml \
#       params/hover_rotor2_half_cut.yaml
#
# With fraction 0.3 it comes down gently: a landing, not a crash (the proposed method lifts
# off again and holds about 0.5 m, its payload on the floor).
/fts/plant:
  ros__parameters:
    scenario:
      initial_position_m: [0.0, 0.0, 1.5]
      goal_m: [0.0, 0.0, 1.5]
      damage:
        time_s: [5.0]
        rotor: [2]
        fraction: [0.5]
