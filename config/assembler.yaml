# The Assembler: a chain of Stewart platforms (SPs). Defaults are the paper's
# Section 5 table (see ../shared/paper/NOTES.md for the settled readings).
# ROS parameter-file form so every node and the offline `assembler` tool read
# the same file. SI units (m, kg, N, m/s^2); angles in degrees where the key
# says `_deg`. Frames: plate 0 is `base_link`; plate i's frame has its origin
# at the centre of the plate's exterior face.
/**:
  ros__parameters:
    assembler:
      num_sps: 4
      # SP 0 joint tables, row-major x,y,z per leg (6 legs, 18 numbers), m.
      # bottom: leg bottom joints in the SP's bottom-plate frame.
      # top: leg top joints in the SP's top-plate frame at rest.
      # Odd SPs use both tables pre-rotated about z by odd_sp_rotation_deg
      # (eqs. 28-29), so the shared plate between two SPs has one frame.
      joints:
        bottom: [0.150037, -0.040202, 0.016637,
                 0.150037, 0.040202, 0.016637,
                 -0.040202, 0.150037, 0.016637,
                 -0.109834, 0.109834, 0.016637,
                 -0.109834, -0.109834, 0.016637,
                 -0.040202, -0.150037, 0.016637]
        top: [0.109834, -0.109834, -0.016637,
              0.109834, 0.109834, -0.016637,
              0.040202, 0.150037, -0.016637,
              -0.150037, 0.040202, -0.016637,
              -0.150037, -0.040202, -0.016637,
              0.040202, -0.150037, -0.016637]
        odd_sp_rotation_deg: 30.0
      # Rest pose of every SP's top plate in its bottom-plate frame (TAA:
      # x, y, z in m, rotation vector in rad).
      rest_pose: [0.0, 0.0, 0.5069351, 0.0, 0.0, 0.0]
      leg:
        length_min: 0.38044          # m
        length_max: 0.580434         # m
        angle_max_deg: 55.0          # leg deviation from rest, both ends
        motor_mass: 0.2              # kg, at the leg bottom
        motor_cog: 0.089             # m from the bottom joint along the leg
        shaft_mass: 0.15             # kg, at the leg top
        shaft_cog: 0.05              # m from the top joint along the leg
        force_max: 889.644           # N (200 lbf), |compression| and |tension|
        # Actuator limits used to time trajectories (typical small linear actuators).
        velocity_max: 0.025          # m/s
        acceleration_max: 0.1        # m/s^2
        # Collision geometry (optional key; msg_docs/scene.md): each leg is a capsule
        # of this radius from its bottom joint to its top joint.
        radius: 0.02                 # m
      # Collision geometry (optional keys; msg_docs/scene.md): each plate is a disc
      # (cylinder) of this radius and thickness on the inner side of its exterior
      # face; an interior plate is two plates back to back (2 x thickness).
      plate:
        radius: 0.19                 # m (the joint circle's radius is 0.155 m)
        thickness: 0.02              # m
      plate_rotation_max_deg: 60.0   # R[k,k] >= cos(this), k = x, y, z
      # One mass per plate, base first (num_sps + 1). An interior plate is two
      # 7.235 kg halves.
      plate_masses: [7.235, 14.47, 14.47, 14.47, 7.235]
      payload:
        mass: 5.0                    # kg at the end effector
        point: [0.0, 0.0, 0.0]       # m, in the end-effector (top plate) frame
      gravity: [0.0, 0.0, -9.81]     # m/s^2 in base_link
