#include "rold/sim/corpus.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "rold/shards/example.h"
#include "rold/sim/rollout.h"
#include "rold/sim/scene.h"
#include "rold/sim/tfds_writer.h"

namespace rold::sim {

namespace {

using GK = GripperConvention::Kind;
using TF = TaskFamily;
using M = CameraMount;

ActionSpec spec(ActionKind kind, GripperConvention g, double pos_scale = 1, double rot_scale = 1) {
  ActionSpec a;
  a.kind = kind;
  a.gripper = g;
  a.pos_scale = pos_scale;
  a.rot_scale = rot_scale;
  return a;
}
const GripperConvention kRelClose{GK::kRelative, true, -1, 1};
const GripperConvention kBinPmClose{GK::kBinary, true, -1, 1};
const GripperConvention kBinPmOpen{GK::kBinary, false, -1, 1};
const GripperConvention kBin01Close{GK::kBinary, true, 0, 1};
const GripperConvention kBin01Open{GK::kBinary, false, 0, 1};
const GripperConvention kCont01Close{GK::kContinuous, true, 0, 1};
const GripperConvention kCont01Open{GK::kContinuous, false, 0, 1};
const GripperConvention kNoGripper{GK::kNone, true, 0, 1};
constexpr double kDeg = 180.0 / M_PI;

std::vector<ActionKeySpec> dict_keys(bool gripper = true, const std::string& gkey = "gripper_closedness_action",
                                     const std::string& gdtype = "float32") {
  std::vector<ActionKeySpec> k = {{"action/world_vector", 3}, {"action/rotation_delta", 3}};
  if (gripper) k.push_back({"action/" + gkey, 1, gdtype});
  return k;
}
std::vector<ActionKeySpec> flat(int n) { return {{"action", n}}; }

std::vector<SubsetSpec> build_subsets() {
  std::vector<SubsetSpec> v;
  auto add = [&](SubsetSpec s) { v.push_back(std::move(s)); };
  const std::vector<std::string> kEeState = {"ee_pos", "ee_quat", "gripper_width"};
  {
    SubsetSpec s;
    s.name = "sim_fractal_ur5"; s.imitates = "fractal20220817_data"; s.embodiment = "sim_ur5";
    s.tasks = {TF::kPickPlace, TF::kOpenDrawer, TF::kLift, TF::kPush}; s.hz = 5;
    s.action = spec(ActionKind::kDeltaPosEuler, kRelClose);
    s.action_keys = dict_keys(); s.terminate_key = true;
    s.instruction_in_observation = true; s.language_embedding = true;
    s.views = {{"image", M::kFront, 256, 320}};
    s.state = {{"base_pose_tool_reached", {"ee_pos", "ee_quat"}}, {"gripper_closed", {"gripper_width"}}};
    s.glitches = true;
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_bridge_widowx"; s.imitates = "bridge"; s.embodiment = "sim_widowx";
    s.tasks = {TF::kPickPlace, TF::kPush, TF::kOpenDrawer, TF::kStack, TF::kReach}; s.hz = 5;
    s.action = spec(ActionKind::kDeltaPosEuler, kBin01Open);
    s.action_keys = dict_keys(true, "open_gripper", "bool"); s.terminate_key = true;
    s.instruction_in_observation = true; s.language_embedding = true;
    s.views = {{"image", M::kOverShoulder, 150, 200}};
    s.state = {{"state", {"ee_pos", "ee_euler", "gripper_width"}}};
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_taco_play_panda"; s.imitates = "taco_play"; s.embodiment = "sim_panda";
    s.tasks = {TF::kOpenDrawer, TF::kPressButton, TF::kLift, TF::kOpenDoor}; s.hz = 15;
    s.action = spec(ActionKind::kDeltaPosEuler, kBinPmOpen);
    s.action_keys = {{"action/rel_actions_world", 7}}; s.terminate_key = true;
    s.instruction_in_observation = true;
    s.views = {{"rgb_static", M::kFront, 150, 200}, {"rgb_gripper", M::kWrist, 84, 84}};
    s.state = {{"robot_obs", {"ee_pos", "ee_euler", "gripper_width"}}};
    s.defect = SubsetSpec::Defect::kNaN;
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_jaco_play"; s.imitates = "jaco_play"; s.embodiment = "sim_jaco";
    s.tasks = {TF::kPickPlace, TF::kLift, TF::kReach, TF::kPush}; s.hz = 10;
    s.action = spec(ActionKind::kJointVelocity, kRelClose);
    s.action_keys = {{"action/joint_velocity", 5}, {"action/gripper_closedness_action", 1}};
    s.eef_delta_keys = true; s.terminate_key = true;
    s.instruction_in_observation = true; s.language_embedding = true;
    s.views = {{"image", M::kFront, 128, 128}, {"image_wrist", M::kWrist, 84, 84}};
    s.state = {{"joint_pos", {"joint_pos", "gripper_width"}}, {"end_effector_cartesian_pos", {"ee_pos", "ee_quat"}}};
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_berkeley_autolab_ur5"; s.imitates = "berkeley_autolab_ur5"; s.embodiment = "sim_ur5";
    s.tasks = {TF::kStack, TF::kPickPlace, TF::kOpenDrawer}; s.hz = 5;
    s.action = spec(ActionKind::kDeltaPosEuler, kRelClose);
    s.action_keys = dict_keys(); s.terminate_key = true;
    s.instruction_in_observation = true; s.language_embedding = true;
    s.views = {{"image", M::kFront, 120, 160}, {"hand_image", M::kWrist, 96, 96}};
    s.state = {{"robot_state", {"ee_pos", "ee_quat", "gripper_width"}}};
    s.defect = SubsetSpec::Defect::kTooShort;
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_viola_panda"; s.imitates = "viola"; s.embodiment = "sim_panda";
    s.tasks = {TF::kOpenDrawer, TF::kStack, TF::kPickPlace}; s.hz = 20;
    s.action = spec(ActionKind::kDeltaPosEuler, kBinPmClose);
    s.action_keys = dict_keys(); s.terminate_key = true;
    s.instruction_in_observation = true;
    s.views = {{"agentview_rgb", M::kFront, 96, 96}, {"eye_in_hand_rgb", M::kWrist, 96, 96}};
    s.state = {{"ee_states", {"ee_matrix"}}, {"gripper_states", {"gripper_width"}}};
    s.glitches = true;
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_roboturk_sawyer"; s.imitates = "roboturk"; s.embodiment = "sim_sawyer";
    s.tasks = {TF::kStack, TF::kLift}; s.hz = 10;
    s.action = spec(ActionKind::kDeltaPosEuler, kBin01Close);
    s.action_keys = dict_keys(); s.terminate_key = true;
    s.instruction_in_observation = true; s.language_embedding = true;
    s.views = {{"front_rgb", M::kSide, 150, 200}};
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_toto_panda"; s.imitates = "toto"; s.embodiment = "sim_panda";
    s.tasks = {TF::kPickPlace, TF::kPush}; s.hz = 15;
    s.action = spec(ActionKind::kAbsPosEuler, kBin01Open);
    s.action_keys = dict_keys(true, "open_gripper", "bool"); s.terminate_key = true;
    s.instruction_in_observation = true; s.language_embedding = true;
    s.views = {{"image", M::kFront, 128, 128}};
    s.state = {{"state", {"ee_pos", "ee_euler"}}};
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_language_table"; s.imitates = "language_table"; s.embodiment = "sim_pusher";
    s.tasks = {TF::kPush, TF::kReach}; s.hz = 10;
    s.action = spec(ActionKind::kPlanar2D, kNoGripper);
    s.action_keys = flat(2);
    s.instruction_in_observation = true;
    s.views = {{"rgb", M::kTop, 90, 160}};
    s.state = {{"effector_translation", {"ee_pos"}}};
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_stanford_hydra_panda"; s.imitates = "stanford_hydra_dataset_converted_externally_to_rlds";
    s.embodiment = "sim_panda";
    s.tasks = {TF::kOpenDoor, TF::kOpenDrawer, TF::kPickPlace, TF::kStack}; s.hz = 10;
    s.action = spec(ActionKind::kDeltaPosEuler, kBin01Close);
    s.action_keys = flat(7); s.language_embedding = true;
    s.views = {{"image", M::kFront, 120, 160}, {"wrist_image", M::kWrist, 120, 160}};
    s.state = {{"state", {"ee_pos", "ee_quat", "ee_euler", "gripper_width"}}};
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_austin_buds_panda"; s.imitates = "austin_buds_dataset_converted_externally_to_rlds";
    s.embodiment = "sim_panda";
    s.tasks = {TF::kLift, TF::kPickPlace}; s.hz = 20;
    // Positions normalized to [-1, 1] by the per-step limit (0.25 m/s / 20 Hz).
    s.action = spec(ActionKind::kDeltaPosEuler, kBinPmClose, 1.0 / 0.0125, 1.0);
    s.action_keys = flat(7); s.language_embedding = true;
    s.views = {{"image", M::kFront, 96, 96}, {"wrist_image", M::kWrist, 96, 96}};
    s.state = {{"state", {"ee_pos", "ee_quat", "gripper_width"}}};
    s.glitches = true;
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_nyu_franka_play_sawyer"; s.imitates = "nyu_franka_play_dataset_converted_externally_to_rlds";
    s.embodiment = "sim_sawyer";
    s.tasks = {TF::kOpenDrawer, TF::kPressButton, TF::kOpenDoor}; s.hz = 10;
    s.action = spec(ActionKind::kDeltaPosEuler, kCont01Open);
    s.action_keys = flat(7);
    s.views = {{"image", M::kSide, 128, 128}, {"image_additional_view", M::kFront, 128, 128}};
    s.state = {{"state", {"ee_pos", "ee_euler", "gripper_width"}}};
    s.defect = SubsetSpec::Defect::kNaN;
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_ucsd_kitchen_xarm"; s.imitates = "ucsd_kitchen_dataset_converted_externally_to_rlds";
    s.embodiment = "sim_xarm";
    s.tasks = {TF::kOpenDrawer, TF::kOpenDoor, TF::kPickPlace}; s.hz = 5;
    // Absolute pose in millimetres and degrees, robot base frame.
    s.action = spec(ActionKind::kAbsPosEuler, kBin01Open, 1000.0, kDeg);
    s.action_keys = flat(7);
    s.views = {{"image", M::kFront, 150, 200}};
    s.state = {{"state", {"ee_pos", "ee_euler", "gripper_width"}}};
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_austin_sailor_panda"; s.imitates = "austin_sailor_dataset_converted_externally_to_rlds";
    s.embodiment = "sim_panda";
    s.tasks = {TF::kPickPlace, TF::kStack, TF::kPush}; s.hz = 10;
    s.action = spec(ActionKind::kDeltaPosEuler, kBinPmClose);
    s.action_keys = flat(7); s.language_embedding = true;
    s.views = {{"image", M::kFront, 128, 128}, {"wrist_image", M::kWrist, 128, 128}};
    s.state = {{"state", {"ee_pos", "ee_quat"}}, {"state_gripper", {"gripper_width"}}};
    s.defect = SubsetSpec::Defect::kTooShort;
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_austin_sirius_xarm"; s.imitates = "austin_sirius_dataset_converted_externally_to_rlds";
    s.embodiment = "sim_xarm";
    s.tasks = {TF::kLift, TF::kPressButton, TF::kPickPlace}; s.hz = 20;
    s.action = spec(ActionKind::kDeltaPosEuler, kBinPmClose);
    s.action_keys = flat(7); s.language_embedding = true;
    s.views = {{"image", M::kFront, 84, 84}, {"wrist_image", M::kWrist, 84, 84}};
    s.state = {{"state", {"ee_pos", "ee_quat", "gripper_width"}}};
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_iamlab_pickup_insert_xarm"; s.imitates = "iamlab_cmu_pickup_insert_converted_externally_to_rlds";
    s.embodiment = "sim_xarm";
    s.tasks = {TF::kInsertion, TF::kPickPlace, TF::kLift}; s.hz = 10;
    s.action = spec(ActionKind::kAbsPosQuat, kBin01Open);
    s.action_keys = flat(8);
    s.views = {{"image", M::kFront, 144, 256}, {"wrist_image", M::kWrist, 120, 160}};
    s.state = {{"state", {"ee_pos", "ee_quat", "gripper_width"}}};
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_tokyo_lsmo_ur5"; s.imitates = "tokyo_u_lsmo_converted_externally_to_rlds"; s.embodiment = "sim_ur5";
    s.tasks = {TF::kPickPlace, TF::kLift}; s.hz = 10;
    s.action = spec(ActionKind::kDeltaPosEuler, kCont01Close);
    s.action_keys = flat(7);
    s.views = {{"image", M::kFront, 120, 120}};
    s.state = {{"state", {"ee_pos", "ee_euler", "gripper_width"}}};
    s.glitches = true;
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_usc_cloth_sawyer"; s.imitates = "usc_cloth_sim_converted_externally_to_rlds";
    s.embodiment = "sim_sawyer";
    s.tasks = {TF::kLift, TF::kPickPlace, TF::kReach}; s.hz = 10;
    s.action = spec(ActionKind::kDeltaPos, GripperConvention{GK::kContinuous, true, 0, 0.8f});
    s.action_keys = flat(4);
    s.views = {{"image", M::kSide, 64, 64}};
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_utaustin_mutex_panda"; s.imitates = "utaustin_mutex"; s.embodiment = "sim_panda";
    s.tasks = {TF::kOpenDoor, TF::kOpenDrawer, TF::kPressButton}; s.hz = 10;
    // Rotation normalized: 1.0 = the per-step limit (1.5 rad/s / 10 Hz).
    s.action = spec(ActionKind::kDeltaPosEuler, kBinPmClose, 1.0, 1.0 / 0.15);
    s.action_keys = flat(7); s.language_embedding = true;
    s.views = {{"image", M::kFront, 128, 128}, {"wrist_image", M::kWrist, 128, 128}};
    s.state = {{"state", {"ee_pos", "ee_quat", "gripper_width"}}};
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_dlr_edan_ur5"; s.imitates = "dlr_edan_shared_control_converted_externally_to_rlds";
    s.embodiment = "sim_ur5";
    s.tasks = {TF::kPickPlace, TF::kPush, TF::kLift}; s.hz = 5;
    s.action = spec(ActionKind::kDeltaPosEuler, kBin01Close);
    s.action_keys = flat(7);
    s.views = {{"image", M::kFront, 144, 256}};
    s.state = {{"state", {"ee_pos", "ee_euler", "gripper_width"}}};
    s.glitches = true;
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_asu_table_top_xarm"; s.imitates = "asu_table_top_converted_externally_to_rlds";
    s.embodiment = "sim_xarm";
    s.tasks = {TF::kPickPlace, TF::kStack}; s.hz = 12.5;
    s.action = spec(ActionKind::kAbsPosEuler, kCont01Close);
    s.action_keys = flat(7);
    s.views = {{"image", M::kFront, 128, 128}};
    s.state = {{"state", {"ee_pos", "ee_euler", "gripper_width"}}};
    s.defect = SubsetSpec::Defect::kNaN;
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_nyu_rot_xarm"; s.imitates = "nyu_rot_dataset_converted_externally_to_rlds"; s.embodiment = "sim_xarm";
    s.tasks = {TF::kPush, TF::kReach, TF::kLift}; s.hz = 5;
    s.action = spec(ActionKind::kDeltaPosQuat, kBinPmClose);
    s.action_keys = flat(8);
    s.views = {{"image", M::kFront, 84, 84}};
    s.state = {{"state", {"ee_pos", "ee_quat", "gripper_width"}}};
    s.defect = SubsetSpec::Defect::kTooShort;
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_kuka_panda"; s.imitates = "kuka"; s.embodiment = "sim_panda";
    s.tasks = {TF::kLift, TF::kPickPlace}; s.hz = 10;
    s.action = spec(ActionKind::kDeltaPosEuler, kRelClose);
    s.action_keys = dict_keys(); s.terminate_key = true;
    s.instruction_in_observation = true; s.language_embedding = true;
    s.views = {{"image", M::kFront, 128, 160}};
    s.state = {{"gripper_closed", {"gripper_width"}}};
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_berkeley_cable_routing_widowx"; s.imitates = "berkeley_cable_routing"; s.embodiment = "sim_widowx";
    s.tasks = {TF::kPush, TF::kReach}; s.hz = 10;
    s.action = spec(ActionKind::kDeltaPosEuler, kNoGripper);
    s.action_keys = dict_keys(false); s.terminate_key = true;
    s.instruction_in_observation = true;
    s.views = {{"image", M::kFront, 128, 128}, {"top_image", M::kTop, 96, 96}, {"wrist45_image", M::kWrist, 96, 96}};
    s.state = {{"robot_state", {"ee_pos", "ee_quat"}}};
    add(s);
  }
  // ---- to be excluded by ingest -------------------------------------------------------
  {
    SubsetSpec s;
    s.name = "sim_gnm_wheeled_base"; s.imitates = "gnm_* (wheeled navigation)"; s.embodiment = "sim_stretch_base";
    s.tasks = {TF::kNavigate}; s.hz = 5;
    s.action = spec(ActionKind::kBaseVelocity, kNoGripper);
    s.action_keys = flat(2);
    s.views = {{"image", M::kBaseFront, 96, 128}};
    s.state = {{"position", {"base_pose"}}};
    s.include = false; s.exclude_kind = "navigation"; s.exclude_reason = "wheeled-base navigation, no manipulation";
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_aloha_bimanual"; s.imitates = "bimanual xarm / aloha"; s.embodiment = "sim_aloha";
    s.tasks = {TF::kBimanualLift}; s.hz = 10;
    s.action = spec(ActionKind::kBimanualDeltaEuler, kBinPmClose);
    s.action_keys = flat(14);
    s.views = {{"image", M::kTop, 96, 96}, {"left_wrist_image", M::kWrist, 84, 84}};
    s.state = {{"state", {"ee_pos", "ee1_pos", "gripper_width", "gripper1_width"}}};
    s.include = false; s.exclude_kind = "bimanual"; s.exclude_reason = "bi-manual: two arms, 14-D action";
    add(s);
  }
  {
    SubsetSpec s;
    s.name = "sim_rpt_joint_jaco"; s.imitates = "berkeley_rpt (joint-space actions)"; s.embodiment = "sim_jaco";
    s.tasks = {TF::kLift, TF::kReach}; s.hz = 10;
    // Joint deltas per step (rad per step), no end-effector equivalent stored.
    s.action = spec(ActionKind::kJointVelocity, kBin01Close, 1.0, 1.0 / 10.0);
    s.action_keys = flat(6);
    s.views = {{"hand_image", M::kWrist, 96, 128}};
    s.state = {{"joint_pos", {"joint_pos"}}};
    s.include = false; s.exclude_kind = "ambiguous_action";
    s.exclude_reason = "joint-space deltas only: no end-effector action to map to the unified 7-D space";
    add(s);
  }
  return v;
}

}  // namespace

const std::vector<SubsetSpec>& corpus_subsets() {
  static const std::vector<SubsetSpec> kAll = build_subsets();
  return kAll;
}

Result<PresetSpec> find_preset(const std::string& name) {
  if (name == "tiny") return PresetSpec{"tiny", 2, 1, false};
  if (name == "default") return PresetSpec{"default", 8, 2, true};
  if (name == "oxe24") return PresetSpec{"oxe24", 20, 4, true};
  if (name == "full") return PresetSpec{"full", 200, 20, true};
  return invalid_argument("unknown preset '" + name + "' (tiny, default, oxe24, full)");
}

std::vector<float> instruction_embedding(const std::string& text) {
  std::vector<float> v(512, 0.0f);
  std::string t = " " + text + " ";
  for (auto& c : t) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  for (size_t i = 0; i + 3 <= t.size(); ++i) {
    const uint64_t h = derive_seed(0, std::string_view(t).substr(i, 3), 7);
    v[h % 512] += (h >> 32) & 1 ? 1.0f : -1.0f;
  }
  double n = 0;
  for (float x : v) n += static_cast<double>(x) * x;
  n = std::sqrt(n);
  if (n > 0)
    for (float& x : v) x = static_cast<float>(x / n);
  return v;
}

namespace {

// ---- one subset -------------------------------------------------------------------

std::vector<TfdsLeaf> leaves_of(const SubsetSpec& s, const std::vector<int>& state_dims) {
  using L = TfdsLeaf;
  std::vector<L> leaves;
  auto tensor = [&](std::string path, std::vector<int64_t> shape, std::string dtype, std::string desc) {
    L l;
    l.path = std::move(path);
    l.type = shape.empty() ? L::Type::kScalar : L::Type::kTensor;
    l.dtype = std::move(dtype);
    l.shape = std::move(shape);
    l.encoding = "none";
    l.description = std::move(desc);
    leaves.push_back(std::move(l));
  };
  for (const auto& k : s.action_keys)
    tensor("steps/" + k.key, k.length == 1 && k.key != "action" ? std::vector<int64_t>{} : std::vector<int64_t>{k.length},
           k.dtype, std::string("Action (") + action_kind_name(s.action.kind) + "), see docs/sim.md");
  if (s.eef_delta_keys) {
    tensor("steps/action/world_vector", {3}, "float32", "Realized end-effector position delta (m)");
    tensor("steps/action/rotation_delta", {3}, "float32", "Realized end-effector rotation delta (rad, rpy)");
  }
  if (s.terminate_key) tensor("steps/action/terminate_episode", {}, "float32", "1 on the last step");
  for (const auto& v : s.views) {
    L l;
    l.path = "steps/observation/" + v.key;
    l.type = L::Type::kImage;
    l.dtype = "uint8";
    l.shape = {v.height, v.width, 3};
    l.encoding = s.image_format;
    l.description = std::string("Camera ") + camera_name(v.mount) + " RGB";
    leaves.push_back(std::move(l));
  }
  for (size_t i = 0; i < s.state.size(); ++i)
    tensor("steps/observation/" + s.state[i].key, {state_dims[i]}, "float32", "Proprioceptive state");
  if (s.instruction_in_observation) {
    tensor("steps/observation/natural_language_instruction", {}, "string", "Natural language instruction");
    if (s.language_embedding)
      tensor("steps/observation/natural_language_embedding", {512}, "float32", "Instruction embedding (hashed)");
  } else {
    L l;
    l.path = "steps/language_instruction";
    l.type = L::Type::kText;
    l.dtype = "string";
    l.description = "Language Instruction.";
    leaves.push_back(std::move(l));
    if (s.language_embedding) tensor("steps/language_embedding", {512}, "float32", "Instruction embedding (hashed)");
    tensor("steps/discount", {}, "float32", "Discount if provided, default to 1.");
    L f;
    f.path = "episode_metadata/file_path";
    f.type = L::Type::kText;
    f.dtype = "string";
    f.description = "Path to the original data file.";
    leaves.push_back(std::move(f));
  }
  L skill;  // what the ingest stores as episode_metadata/skill (the t-SNE's colour)
  skill.path = "episode_metadata/skill";
  skill.type = L::Type::kText;
  skill.dtype = "string";
  skill.description = "Task family of the episode (rold's simulator).";
  leaves.push_back(std::move(skill));
  tensor("steps/reward", {}, "float32", "Reward if provided, 1 on final step for demos.");
  tensor("steps/is_first", {}, "bool", "True on first step of the episode.");
  tensor("steps/is_last", {}, "bool", "True on last step of the episode.");
  tensor("steps/is_terminal", {}, "bool", "True on last step of the episode if it is a terminal step, True for demos.");
  return leaves;
}

std::vector<double> state_values(const StateSpec& st, const Observation& o) {
  std::vector<double> out;
  for (const auto& f : st.fields) {
    if (f == "ee_matrix") {
      const auto& p = o.low_dim.at("ee_pos");
      const auto& q = o.low_dim.at("ee_quat");
      const Eigen::Matrix3d r = Quat(q[3], q[0], q[1], q[2]).toRotationMatrix();
      for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) out.push_back(i < 3 ? (j < 3 ? r(i, j) : p[i]) : (j < 3 ? 0.0 : 1.0));
      continue;
    }
    auto it = o.low_dim.find(f);
    if (it == o.low_dim.end()) continue;  // checked when the subset starts
    out.insert(out.end(), it->second.begin(), it->second.end());
  }
  return out;
}

struct EpisodeData {
  EpisodeRecord rec;
  std::vector<std::vector<float>> eef;  // realized [dpos, drot] per step (eef_delta_keys)
};

std::string jpeg_or_png(const Image& im, const std::string& format) {
  cv::Mat rgb(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.rgb.data()));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  std::vector<uchar> buf;
  if (format == "png") cv::imencode(".png", bgr, buf);
  else cv::imencode(".jpg", bgr, buf, {cv::IMWRITE_JPEG_QUALITY, 90});
  return std::string(buf.begin(), buf.end());
}

// Builds the serialized Example of one episode.
void serialize_episode(const SubsetSpec& s, TaskFamily task, const EpisodeRecord& rec,
                       const std::vector<std::vector<float>>& eef, const std::string& file_path, std::string* out) {
  const size_t T = rec.actions.size();
  shards::ExampleBuilder b;
  std::map<std::string, std::vector<float>> floats;
  std::map<std::string, std::vector<int64_t>> ints;
  std::map<std::string, std::vector<std::string>> bytes;
  // actions
  size_t at = 0;
  for (const auto& k : s.action_keys) {
    const std::string key = "steps/" + k.key;
    for (size_t t = 0; t < T; ++t)
      for (int i = 0; i < k.length; ++i) {
        const float v = rec.actions[t][at + i];
        if (k.dtype == "bool") ints[key].push_back(v > 0.5f ? 1 : 0);
        else floats[key].push_back(v);
      }
    at += k.length;
  }
  if (s.eef_delta_keys)
    for (size_t t = 0; t < T; ++t) {
      for (int i = 0; i < 3; ++i) floats["steps/action/world_vector"].push_back(eef[t][i]);
      for (int i = 3; i < 6; ++i) floats["steps/action/rotation_delta"].push_back(eef[t][i]);
    }
  if (s.terminate_key)
    for (size_t t = 0; t < T; ++t) floats["steps/action/terminate_episode"].push_back(t + 1 == T ? 1.0f : 0.0f);
  // observations
  for (size_t v = 0; v < s.views.size(); ++v) {
    auto& list = bytes["steps/observation/" + s.views[v].key];
    for (size_t t = 0; t < T; ++t) list.push_back(jpeg_or_png(rec.observations[t].images[v], s.image_format));
  }
  for (const auto& st : s.state) {
    auto& list = floats["steps/observation/" + st.key];
    for (size_t t = 0; t < T; ++t)
      for (double x : state_values(st, rec.observations[t])) list.push_back(static_cast<float>(x));
  }
  const std::vector<float> emb = instruction_embedding(rec.instruction);
  const std::string text_key =
      s.instruction_in_observation ? "steps/observation/natural_language_instruction" : "steps/language_instruction";
  const std::string emb_key =
      s.instruction_in_observation ? "steps/observation/natural_language_embedding" : "steps/language_embedding";
  for (size_t t = 0; t < T; ++t) {
    bytes[text_key].push_back(rec.instruction);
    if (s.language_embedding) floats[emb_key].insert(floats[emb_key].end(), emb.begin(), emb.end());
    const bool last = t + 1 == T;
    floats["steps/reward"].push_back(last && rec.success ? 1.0f : 0.0f);
    ints["steps/is_first"].push_back(t == 0 ? 1 : 0);
    ints["steps/is_last"].push_back(last ? 1 : 0);
    ints["steps/is_terminal"].push_back(last && rec.success ? 1 : 0);
    if (!s.instruction_in_observation) floats["steps/discount"].push_back(1.0f);
  }
  if (!s.instruction_in_observation) bytes["episode_metadata/file_path"].push_back(file_path);
  bytes["episode_metadata/skill"].push_back(task_family_name(task));
  for (auto& [k, v] : floats) b.add_floats(k, v);
  for (auto& [k, v] : ints) b.add_int64s(k, v);
  for (auto& [k, v] : bytes) b.add_bytes(k, std::span<const std::string>(v));
  b.serialize(out);
}

EnvConfig env_config(const SubsetSpec& s, TaskFamily task) {
  EnvConfig c;
  c.embodiment = s.embodiment;
  c.task = task;
  c.action = s.action;
  c.control_hz = s.hz;
  for (const auto& v : s.views) c.cameras.push_back({v.mount, v.height, v.width});
  return c;
}

struct Counters {
  std::atomic<long> frames{0}, control_steps{0}, physics_steps{0};
};

Result<SubsetReport> generate_subset(const SubsetSpec& s, const GenerateOptions& opt, int episodes,
                                     Counters* counters) {
  SubsetReport rep;
  rep.name = s.name;
  rep.include = s.include;
  const std::string dir = opt.output + "/" + s.name + "/0.1.0";
  std::map<TaskFamily, std::unique_ptr<Env>> envs;
  auto env_for = [&](TaskFamily t) -> Result<Env*> {
    auto it = envs.find(t);
    if (it != envs.end()) return it->second.get();
    ROLD_ASSIGN_OR_RETURN(auto env, Env::create(env_config(s, t)));
    Env* p = env.get();
    envs[t] = std::move(env);
    return p;
  };
  // State dimensions from one observation (they do not depend on the task).
  ROLD_ASSIGN_OR_RETURN(Env * probe, env_for(s.tasks[0]));
  ROLD_ASSIGN_OR_RETURN(Observation o0, probe->reset(derive_seed(opt.seed, s.name, 1u << 30)));
  std::vector<int> state_dims;
  for (const auto& st : s.state) {
    for (const auto& f : st.fields)
      if (f != "ee_matrix" && !o0.low_dim.count(f))
        return internal_error("subset " + s.name + ": state field '" + f + "' is not observed");
    state_dims.push_back(static_cast<int>(state_values(st, o0).size()));
  }
  TfdsWriterOptions wo;
  wo.description = "rold simulated subset imitating " + s.imitates + " (embodiment " + s.embodiment +
                   ", action " + action_kind_name(s.action.kind) + "); see docs/sim.md";
  wo.target_shard_bytes = 32u << 20;
  ROLD_ASSIGN_OR_RETURN(auto writer, TfdsWriter::create(dir, s.name, "0.1.0", leaves_of(s, state_dims), wo));

  const bool with_defect = opt.preset.defects && s.defect != SubsetSpec::Defect::kNone && s.include;
  const int total = episodes + (with_defect ? 1 : 0);
  const int defect_at = with_defect ? static_cast<int>(derive_seed(opt.seed, s.name + "/defect", 0) % total) : -1;
  std::string payload;
  for (int i = 0; i < total; ++i) {
    const uint64_t seed = derive_seed(opt.seed, s.name, static_cast<uint64_t>(i));
    Rng rng(seed);
    const TaskFamily task = s.tasks[static_cast<size_t>(i) % s.tasks.size()];
    ROLD_ASSIGN_OR_RETURN(Env * env, env_for(task));
    RolloutOptions ro;
    ro.noise.sigma = rng.uniform(0.03, 0.12);
    ro.noise.rot_sigma = rng.uniform(0.01, 0.03);
    ro.noise.pause_prob = rng.uniform(0.0, 0.03);
    ro.min_steps = 16;  // the paper's action horizon h: a kept demo is never shorter
    const long frames0 = env->frames_rendered(), phys0 = env->physics_steps();
    ROLD_ASSIGN_OR_RETURN(EpisodeRecord rec, run_expert_episode(*env, seed, ro));
    counters->frames += env->frames_rendered() - frames0;
    counters->physics_steps += env->physics_steps() - phys0;
    counters->control_steps += rec.steps;
    std::vector<std::vector<float>> eef;
    if (s.eef_delta_keys) {
      // The end-effector delta each joint-velocity action realized (from the recorded poses).
      for (int t = 0; t < rec.steps; ++t) {
        const auto& a = rec.observations[t].low_dim;
        const auto& b = (t + 1 < rec.steps) ? rec.observations[t + 1].low_dim : a;
        const auto& pa = a.at("ee_pos");
        const auto& pb = b.at("ee_pos");
        const auto& qa = a.at("ee_quat");
        const auto& qb = b.at("ee_quat");
        const Quat ra(qa[3], qa[0], qa[1], qa[2]), rb(qb[3], qb[0], qb[1], qb[2]);
        const Vec3 dr = quat_to_euler(rb * ra.inverse());
        eef.push_back({static_cast<float>(pb[0] - pa[0]), static_cast<float>(pb[1] - pa[1]),
                       static_cast<float>(pb[2] - pa[2]), static_cast<float>(dr.x()), static_cast<float>(dr.y()),
                       static_cast<float>(dr.z())});
      }
    }
    // Sensor glitches: a few logged actions blown up 20-60x (the executed ones were fine).
    if (s.glitches && s.include && rec.steps > 4 && rng.bernoulli(0.35)) {
      const int t = 1 + rng.uniform_int(rec.steps - 2);
      const float k = static_cast<float>(rng.uniform(20, 60)) * (rng.bernoulli(0.5) ? 1.0f : -1.0f);
      for (int d = 0; d < std::min<int>(3, static_cast<int>(rec.actions[t].size())); ++d) rec.actions[t][d] *= k;
      ++rep.glitch_steps;
    }
    if (i == defect_at) {
      if (s.defect == SubsetSpec::Defect::kNaN) {
        const int t = rng.uniform_int(rec.steps);
        rec.actions[t][0] = std::nanf("");
        rep.defects.push_back("episode " + std::to_string(i) + ": nan action at step " + std::to_string(t));
      } else {
        const int keep = std::min(rec.steps, 5);
        rec.actions.resize(keep);
        rec.observations.resize(keep);
        rec.success_at.resize(keep);
        if (!eef.empty()) eef.resize(keep);
        rec.steps = keep;
        rec.success = false;
        rep.defects.push_back("episode " + std::to_string(i) + ": too short (" + std::to_string(keep) + " steps)");
      }
    }
    serialize_episode(s, task, rec, eef, "sim://" + s.name + "/episode_" + std::to_string(i), &payload);
    const std::string split = (total >= 10 && i % 10 == 9) ? "val" : "train";
    ROLD_RETURN_IF_ERROR(writer->write_episode(split, payload));
    rep.bytes += payload.size();
    ++rep.episodes;
    rep.steps += rec.steps;
    rep.successes += rec.success ? 1 : 0;
  }
  ROLD_RETURN_IF_ERROR(writer->finish());
  return rep;
}

}  // namespace

Result<GenerateReport> generate_corpus(const GenerateOptions& opt) {
  if (opt.output.empty()) return invalid_argument("generate: --output is required");
  std::error_code ec;
  std::filesystem::create_directories(opt.output, ec);
  if (ec) return io_error("cannot create " + opt.output + ": " + ec.message());
  std::vector<const SubsetSpec*> todo;
  for (const auto& s : corpus_subsets())
    if (opt.only.empty() || std::find(opt.only.begin(), opt.only.end(), s.name) != opt.only.end()) todo.push_back(&s);
  for (const auto& n : opt.only)
    if (std::none_of(todo.begin(), todo.end(), [&](const SubsetSpec* s) { return s->name == n; }))
      return invalid_argument("generate: unknown subset '" + n + "'");
  const auto t0 = std::chrono::steady_clock::now();
  GenerateReport report;
  report.subsets.resize(todo.size());
  std::vector<Status> status(todo.size());
  Counters counters;
  std::atomic<size_t> next{0}, done{0};
  std::mutex print;
  auto worker = [&] {
    for (size_t i; (i = next++) < todo.size();) {
      const SubsetSpec& s = *todo[i];
      const int n = s.include ? (opt.episodes_override > 0 ? opt.episodes_override : opt.preset.episodes)
                              : std::max(1, opt.preset.excluded_episodes);
      auto r = generate_subset(s, opt, n, &counters);
      if (r.ok()) report.subsets[i] = *r;
      else status[i] = r.status();
      const size_t d = ++done;
      if (opt.progress) {
        std::lock_guard<std::mutex> lock(print);
        const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        std::fprintf(stderr, "sim generate: %zu/%zu subsets (%s), %ld frames, %.0f frames/s, %.1f s\n", d,
                     todo.size(), s.name.c_str(), counters.frames.load(), counters.frames.load() / std::max(el, 1e-9),
                     el);
      }
    }
  };
  const int nw = std::clamp(opt.workers, 1, 8);
  std::vector<std::thread> threads;
  for (int w = 0; w < nw; ++w) threads.emplace_back(worker);
  for (auto& t : threads) t.join();
  for (const auto& st : status) ROLD_RETURN_IF_ERROR(st);
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  report.frames = counters.frames;
  report.control_steps = counters.control_steps;
  report.physics_steps = counters.physics_steps;

  nlohmann::ordered_json j;
  j["generator"] = "rold sim generate";
  j["preset"] = opt.preset.name;
  j["seed"] = opt.seed;
  j["subsets"] = nlohmann::ordered_json::array();
  for (size_t i = 0; i < todo.size(); ++i) {
    const SubsetSpec& s = *todo[i];
    const SubsetReport& r = report.subsets[i];
    nlohmann::ordered_json e;
    e["name"] = s.name;
    e["imitates"] = s.imitates;
    e["embodiment"] = s.embodiment;
    e["include"] = s.include;
    if (!s.include) {
      e["exclude_kind"] = s.exclude_kind;
      e["reason"] = s.exclude_reason;
    }
    e["action"] = action_kind_name(s.action.kind);
    e["control_hz"] = s.hz;
    e["episodes"] = r.episodes;
    e["steps"] = r.steps;
    e["expert_successes"] = r.successes;
    e["glitch_steps"] = r.glitch_steps;
    e["defects"] = r.defects;
    e["bytes"] = r.bytes;
    j["subsets"].push_back(e);
  }
  // No timings in the file: it is part of the deterministic output.
  {
    std::ofstream f(opt.output + "/sim_corpus.json");
    f << j.dump(2) << "\n";
    std::ofstream r(opt.output + "/registry.yaml");
    r << corpus_registry_yaml();
    if (!f || !r) return io_error("cannot write the corpus summary under " + opt.output);
  }
  return report;
}

// ---- registry ---------------------------------------------------------------------

std::string corpus_registry_yaml() {
  std::ostringstream y;
  y << "# Registry of the simulated Open-X-style corpus written by `rold sim generate`.\n"
    << "# Generated from tools/sim/src/corpus.cc (`rold sim registry`); do not edit by hand.\n"
    << "# Format: docs/registry.md (configs/oxe.yaml). Keys are relative to steps/.\n"
    << "version: 1\n"
    << "defaults:\n  checks:\n    min_steps: 16   # the action horizon h; the corpus has 5-step defective episodes\n"
    << "subsets:\n";
  auto num = [](double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.9g", v);
    return std::string(b);
  };
  for (const auto& s : corpus_subsets()) {
    y << "  " << s.name << ":\n"
      << "    format: tfds\n"
      << "    embodiment: " << s.embodiment << "\n";
    if (!s.include) {
      y << "    include: false\n    exclude_kind: " << s.exclude_kind << "\n    reason: \"" << s.exclude_reason
        << "\"\n";
      continue;
    }
    // action keys and index mapping into their concatenation
    std::vector<std::string> keys;
    std::vector<int> index(7, -1);
    std::string rotation = "none";
    int rot_off = -1;
    bool absolute = false;
    std::vector<double> scale(6, 1.0);
    const ActionSpec& a = s.action;
    const double ps = 1.0 / a.pos_scale, rs = 1.0 / a.rot_scale;
    const bool degrees = std::fabs(a.rot_scale - kDeg) < 1e-9;
    const bool has_g = a.gripper.kind != GK::kNone;
    if (s.eef_delta_keys) {
      keys = {"action/world_vector", "action/rotation_delta"};
      for (int i = 0; i < 6; ++i) index[i] = i;
      rotation = "euler";
      for (const auto& k : s.action_keys)
        if (k.key.find("gripper") != std::string::npos) {
          keys.push_back(k.key);
          index[6] = 6;
        }
    } else {
      for (const auto& k : s.action_keys) keys.push_back(k.key);
      switch (a.kind) {
        case ActionKind::kDeltaPosEuler:
        case ActionKind::kAbsPosEuler:
          for (int i = 0; i < 6; ++i) index[i] = i;
          if (has_g) index[6] = 6;
          rotation = degrees ? "euler_degrees" : "euler";
          for (int i = 0; i < 3; ++i) scale[i] = ps;
          if (!degrees)
            for (int i = 3; i < 6; ++i) scale[i] = rs;
          absolute = a.kind == ActionKind::kAbsPosEuler;
          break;
        case ActionKind::kDeltaPosQuat:
        case ActionKind::kAbsPosQuat:
          for (int i = 0; i < 3; ++i) index[i] = i;
          if (has_g) index[6] = 7;
          rotation = "quaternion_xyzw";
          rot_off = 3;
          for (int i = 0; i < 3; ++i) scale[i] = ps;
          absolute = a.kind == ActionKind::kAbsPosQuat;
          break;
        case ActionKind::kDeltaPos:
          for (int i = 0; i < 3; ++i) index[i] = i, scale[i] = ps;
          if (has_g) index[6] = 3;
          break;
        case ActionKind::kPlanar2D:
          index[0] = 0; index[1] = 1;
          scale[0] = scale[1] = ps;
          break;
        default:
          break;
      }
    }
    y << "    action:\n      keys: [";
    for (size_t i = 0; i < keys.size(); ++i) y << (i ? ", " : "") << keys[i];
    y << "]\n      index: [";
    for (int i = 0; i < 7; ++i) y << (i ? ", " : "") << index[i];
    y << "]\n      rotation: " << rotation << "\n";
    if (rot_off >= 0) y << "      rotation_offset: " << rot_off << "\n";
    if (absolute) y << "      absolute: true\n";
    if (std::any_of(scale.begin(), scale.end(), [](double v) { return v != 1.0; })) {
      y << "      scale: [";
      for (int i = 0; i < 6; ++i) y << (i ? ", " : "") << num(scale[i]);
      y << "]\n";
    }
    if (has_g) {
      y << "    gripper:\n      kind: " << gripper_kind_name(a.gripper.kind) << "\n"
        << "      close_is_positive: " << (a.gripper.close_is_positive ? "true" : "false") << "\n";
      if (a.gripper.kind != GK::kRelative)
        y << "      range: [" << num(a.gripper.low) << ", " << num(a.gripper.high) << "]\n";
    }
    y << "    views:\n";
    for (const auto& v : s.views) y << "      " << v.key << ": observation/" << v.key << "\n";
    y << "    canonical_view: " << s.views.front().key << "\n";
    if (s.instruction_in_observation) {
      y << "    instruction: observation/natural_language_instruction\n";
      if (s.language_embedding) y << "    language_embedding: observation/natural_language_embedding\n";
    } else {
      y << "    instruction: language_instruction\n";
      if (s.language_embedding) y << "    language_embedding: language_embedding\n";
    }
    if (!s.state.empty()) {
      y << "    state: [";
      for (size_t i = 0; i < s.state.size(); ++i) y << (i ? ", " : "") << "observation/" << s.state[i].key;
      y << "]\n";
    }
  }
  return y.str();
}

}  // namespace rold::sim
