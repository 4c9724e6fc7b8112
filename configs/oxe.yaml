# Subset registry for Open X-Embodiment (docs/registry.md describes every field).
# Keys are relative to the RLDS step ("observation/image" = steps/observation/image).
# action.index: 0-based source dimension per unified slot [x, y, z, roll, pitch, yaw,
# gripper] over the concatenation of action.keys; -1 / null = absent (zero, masked).
# Sources: shared/docs/formats.md section 4 (per-dataset table, gripper conventions, RoLD's
# rt-x_data_cfg.yaml facts). Where formats.md marks a CONFLICT, the RoLD reading is used and
# the entry says so. The 24 included subsets are our reconstruction of RoLD's selection
# (the paper gives the count and the exclusion kinds, not the list).
version: 1
defaults:
  image_size: 224
  jpeg_quality: 90
  keep_jpeg: true
  image_encoder: builtin
  text_encoder: hashed
  low_quantile: 0.01
  high_quantile: 0.99
  checks:
    min_steps: 16                 # the pre-training horizon h
    max_position_jump: 1.0        # m per step between consecutive delta actions
    max_rotation_jump: 0          # off: wrapped delta angles may legitimately jump
    max_gripper_violation_share: 0.05
    max_bad_episode_share: 0.5
    max_clipped_share: 0.1

subsets:
  # ---- family 1 ("Google-converted": action is a dict, language inside observation) ----
  fractal20220817_data:
    embodiment: google_robot
    action: {keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action],
             index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: relative, close_is_positive: true, threshold: 0.1}
    views: {image: observation/image}
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
  bridge:
    embodiment: widowx
    action: {keys: [action/world_vector, action/rotation_delta, action/open_gripper],
             index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: false, range: [0, 1]}   # open_gripper: True = open
    views: {image: observation/image}
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
    state: [observation/state]
  taco_play:
    embodiment: franka
    # rel_actions_world = [dx, dy, dz, dyaw, dpitch, droll, gripper] (catalog order).
    action: {keys: [action/rel_actions_world], index: [0, 1, 2, 5, 4, 3, 6], rotation: euler}
    # CONFLICT: the catalog says -1 open / 1 close; RoLD and Octo treat +1 as open. RoLD's reading.
    gripper: {kind: binary, close_is_positive: false, range: [-1, 1]}
    views: {rgb_static: observation/rgb_static, rgb_gripper: observation/rgb_gripper}
    canonical_view: rgb_static
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
  jaco_play:
    embodiment: jaco
    action: {keys: [action/world_vector, action/gripper_closedness_action], index: [0, 1, 2, -1, -1, -1, 3]}
    gripper: {kind: relative, close_is_positive: true, threshold: 0.1}
    views: {image: observation/image, image_wrist: observation/image_wrist}
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
  berkeley_cable_routing:
    embodiment: franka
    action: {keys: [action/world_vector, action/rotation_delta], index: [0, 1, 2, 3, 4, 5, -1], rotation: euler}
    views: {image: observation/image, top_image: observation/top_image, wrist45_image: observation/wrist45_image,
            wrist225_image: observation/wrist225_image}
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
  roboturk:
    embodiment: sawyer
    action: {keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action],
             index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: continuous, close_is_positive: true, range: [-1, 1], threshold: 0.5}   # raw 1 = close
    views: {front_rgb: observation/front_rgb}
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
  nyu_door_opening_surprising_effectiveness:
    embodiment: hello_stretch
    # world_vector / rotation_delta are velocities per the catalog; used as per-step deltas (RoLD).
    action: {keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action],
             index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: relative, close_is_positive: true, threshold: 0.01}   # RoLD force-threshold-0.01
    views: {image: observation/image}
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
  viola:
    embodiment: franka
    action: {keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action],
             index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview_rgb: observation/agentview_rgb, eye_in_hand_rgb: observation/eye_in_hand_rgb}
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
    state: [observation/joint_states, observation/gripper_states]
  berkeley_autolab_ur5:
    embodiment: ur5
    action: {keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action],
             index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: relative, close_is_positive: true, threshold: 0.1}   # 1 close, -1 open, 0 no change
    views: {image: observation/image, hand_image: observation/hand_image}
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
  language_table:
    embodiment: xarm_pusher
    action: {keys: [action], index: [0, 1, -1, -1, -1, -1, -1]}   # planar dx, dy
    views: {rgb: observation/rgb}
    instruction: observation/instruction          # int32[512] UTF-8 bytes, NUL-padded
  columbia_cairlab_pusht_real:
    embodiment: ur5
    # Only x, y move (RoLD stats); the other dimensions are constant and get masked by the statistics.
    action: {keys: [action/world_vector, action/rotation_delta], index: [0, 1, 2, 3, 4, 5, -1], rotation: euler}
    views: {image: observation/image, wrist_image: observation/wrist_image}
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding

  # ---- family 2 ("converted externally": flat action tensor, language at the step) ----
  stanford_hydra_dataset_converted_externally_to_rlds:
    embodiment: franka
    action: {keys: [action], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [0, 1]}
    views: {image: observation/image, wrist_image: observation/wrist_image}
    instruction: language_instruction
    language_embedding: language_embedding
    state: [observation/state]
  austin_buds_dataset_converted_externally_to_rlds:
    embodiment: franka
    action: {keys: [action], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {image: observation/image, wrist_image: observation/wrist_image}
    instruction: language_instruction
    language_embedding: language_embedding
  nyu_franka_play_dataset_converted_externally_to_rlds:
    embodiment: franka
    # [7 joint velocities, 3 EE dxyz, 3 EE drpy, gripper, terminate]: the EE part is used.
    action: {keys: [action], index: [7, 8, 9, 10, 11, 12, 13], rotation: euler}
    gripper: {kind: continuous, close_is_positive: false, range: [-1, 1], threshold: 0.5}   # RoLD open+
    views: {image: observation/image, image_additional_view: observation/image_additional_view}
    instruction: language_instruction
    language_embedding: language_embedding
  ucsd_kitchen_dataset_converted_externally_to_rlds:
    embodiment: xarm
    # Absolute EE pose in millimetres and degrees: converted to metres / delta radians.
    action: {keys: [action], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler_degrees, absolute: true,
             scale: [0.001, 0.001, 0.001, 1, 1, 1]}
    gripper: {kind: binary, close_is_positive: false, range: [0, 1]}   # RoLD open+
    views: {image: observation/image}
    instruction: language_instruction
    language_embedding: language_embedding
  austin_sailor_dataset_converted_externally_to_rlds:
    embodiment: franka
    action: {keys: [action], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {image: observation/image, wrist_image: observation/wrist_image}
    instruction: language_instruction
    language_embedding: language_embedding
  austin_sirius_dataset_converted_externally_to_rlds:
    embodiment: franka
    action: {keys: [action], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {image: observation/image, wrist_image: observation/wrist_image}
    instruction: language_instruction
    language_embedding: language_embedding
  tokyo_u_lsmo_converted_externally_to_rlds:
    embodiment: tokyo_u_arm
    action: {keys: [action], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: continuous, close_is_positive: true, range: [-1, 1], threshold: 0.5}   # all zeros in data
    views: {image: observation/image}
    instruction: language_instruction
    language_embedding: language_embedding
  iamlab_cmu_pickup_insert_converted_externally_to_rlds:
    embodiment: franka
    # [3 EE position, 4 EE quaternion, gripper]: absolute pose -> delta. Quaternion order
    # UNVERIFIED (x, y, z, w assumed, the scipy order of the converter template).
    action: {keys: [action], index: [0, 1, 2, null, null, null, 7], rotation: quaternion_xyzw, rotation_offset: 3,
             absolute: true}
    gripper: {kind: binary, close_is_positive: false, range: [0, 1]}   # RoLD open+
    views: {image: observation/image, wrist_image: observation/wrist_image}
    instruction: language_instruction
    language_embedding: language_embedding
  cmu_stretch:
    embodiment: hello_stretch
    action: {keys: [action], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: continuous, close_is_positive: false, range: [0, 1]}   # RoLD open+
    views: {image: observation/image}
    instruction: language_instruction
    language_embedding: language_embedding
  utokyo_xarm_pick_and_place_converted_externally_to_rlds:
    embodiment: xarm
    action: {keys: [action], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler, absolute: true}
    # CONFLICT: RoLD close-positive, Octo passes it through as "+1 = open". RoLD's reading.
    gripper: {kind: continuous, close_is_positive: true, range: [0, 1]}
    views: {image: observation/image, image2: observation/image2, hand_image: observation/hand_image}
    instruction: language_instruction
    language_embedding: language_embedding
  dlr_edan_shared_control_converted_externally_to_rlds:
    embodiment: dlr_edan
    action: {keys: [action], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [0, 1]}
    views: {image: observation/image}
    instruction: language_instruction
    language_embedding: language_embedding
  asu_table_top_converted_externally_to_rlds:
    embodiment: ur5
    action: {keys: [action], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler, absolute: true}
    # CONFLICT: RoLD close-positive, Octo un-inverted. RoLD's reading.
    gripper: {kind: continuous, close_is_positive: true, range: [0, 1]}
    views: {image: observation/image}
    instruction: language_instruction
    language_embedding: language_embedding
  usc_cloth_sim_converted_externally_to_rlds:
    embodiment: franka_sim
    action: {keys: [action], index: [0, 1, 2, -1, -1, -1, 3]}
    gripper: {kind: continuous, close_is_positive: true, range: [0, 0.8]}
    views: {image: observation/image}
    instruction: language_instruction
    language_embedding: language_embedding

  # ---- excluded, as the paper does: navigation, bi-manual, ambiguous action formats ----
  berkeley_gnm_recon:
    include: false
    exclude_kind: navigation
    reason: wheeled robot navigation (GNM), no manipulation
  berkeley_gnm_cory_hall:
    include: false
    exclude_kind: navigation
    reason: wheeled robot navigation (GNM), no manipulation
  berkeley_gnm_sac_son:
    include: false
    exclude_kind: navigation
    reason: wheeled robot navigation (GNM), no manipulation
  utokyo_saytap_converted_externally_to_rlds:
    include: false
    exclude_kind: navigation
    reason: quadruped locomotion, no manipulation
  utokyo_xarm_bimanual_converted_externally_to_rlds:
    include: false
    exclude_kind: bimanual
    reason: two arms; the unified action is single-arm
  berkeley_rpt_converted_externally_to_rlds:
    include: false
    exclude_kind: ambiguous_action
    reason: joint-space deltas only (and the robot is documented both as Franka and xArm)
  berkeley_mvp_converted_externally_to_rlds:
    include: false
    exclude_kind: ambiguous_action
    reason: joint-space deltas only; gripper sign unverified
  droid:
    include: false
    exclude_kind: ambiguous_action
    reason: flat action is joint velocities; the end-effector velocities live in action_dict
  stanford_kuka_multimodal_dataset_converted_externally_to_rlds:
    include: false
    exclude_kind: ambiguous_action
    reason: the meaning of the last action dimension conflicts (gripper per Octo, yaw per RoLD)
  nyu_rot_dataset_converted_externally_to_rlds:
    include: false
    exclude_kind: ambiguous_action
    reason: action wider than 7 with undocumented extra dimensions
  imperialcollege_sawyer_wrist_cam:
    include: false
    exclude_kind: ambiguous_action
    reason: 8-D action with an undocumented last dimension and a conflicting gripper sign
  kuka:
    include: false
    exclude_kind: other
    reason: disabled in RoLD's configuration (_kuka); 580k episodes of bin picking with zlib-encoded fields
  toto:
    include: false
    exclude_kind: other
    reason: disabled in RoLD's configuration (_toto); absolute actions in a delta-named dict
  utaustin_mutex:
    include: false
    exclude_kind: other
    reason: disabled in RoLD's configuration (_utaustin_mutex)
  cmu_play_fusion:
    include: false
    exclude_kind: other
    reason: disabled in RoLD's configuration (_cmu_play_fusion)
