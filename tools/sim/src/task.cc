// The task families by name, and make_task; the task classes are in tasks_*.cc by family.
#include "rold/sim/task.h"

#include <string>
#include <vector>

#include "task_common.h"

namespace rold::sim {

const char* task_family_name(TaskFamily f) {
  switch (f) {
    case TaskFamily::kReach:
      return "reach";
    case TaskFamily::kPush:
      return "push";
    case TaskFamily::kPickPlace:
      return "pick_place";
    case TaskFamily::kLift:
      return "lift";
    case TaskFamily::kPressButton:
      return "press_button";
    case TaskFamily::kOpenDrawer:
      return "open_drawer";
    case TaskFamily::kOpenDoor:
      return "open_door";
    case TaskFamily::kStack:
      return "stack";
    case TaskFamily::kPickPlaceCan:
      return "pick_place_can";
    case TaskFamily::kInsertion:
      return "insertion";
    case TaskFamily::kNavigate:
      return "navigate";
    case TaskFamily::kBimanualLift:
      return "bimanual_lift";
    case TaskFamily::kNutAssemblySquare:
      return "nut_assembly_square";
    case TaskFamily::kAssembly:
      return "assembly";
    case TaskFamily::kHammer:
      return "hammer";
    case TaskFamily::kBinPicking:
      return "bin_picking";
  }
  return "?";
}

std::vector<TaskFamily> all_task_families() {
  return {TaskFamily::kReach,        TaskFamily::kPush,       TaskFamily::kPickPlace, TaskFamily::kLift,
          TaskFamily::kPressButton,  TaskFamily::kOpenDrawer, TaskFamily::kOpenDoor,  TaskFamily::kStack,
          TaskFamily::kPickPlaceCan, TaskFamily::kInsertion,  TaskFamily::kNavigate,  TaskFamily::kBimanualLift,
          TaskFamily::kNutAssemblySquare, TaskFamily::kAssembly, TaskFamily::kHammer, TaskFamily::kBinPicking};
}

Result<TaskFamily> parse_task_family(const std::string& name) {
  for (TaskFamily f : all_task_families())
    if (name == task_family_name(f)) return f;
  return invalid_argument("unknown task '" + name + "'");
}

bool task_supported(TaskFamily f, ControlKind c) {
  switch (c) {
    case ControlKind::kWheeledBase:
      return f == TaskFamily::kNavigate;
    case ControlKind::kBimanual:
      return f == TaskFamily::kBimanualLift;
    case ControlKind::kPlanarPusher:
      return f == TaskFamily::kReach || f == TaskFamily::kPush;
    case ControlKind::kMocapHand:
    case ControlKind::kJointArm:
      return f != TaskFamily::kNavigate && f != TaskFamily::kBimanualLift;
  }
  return false;
}

Result<std::unique_ptr<Task>> make_task(TaskFamily family, const TaskContext& ctx) {
  if (ctx.robot == nullptr) return invalid_argument("make_task: no robot");
  if (!task_supported(family, ctx.robot->control))
    return invalid_argument(std::string("task '") + task_family_name(family) + "' is not supported by " +
                            ctx.robot->name);
  for (auto make : {detail::make_motion_task, detail::make_pick_task, detail::make_fixture_task,
                    detail::make_assembly_task, detail::make_bin_task})
    if (auto task = make(family, ctx)) return task;
  return internal_error("make_task: unhandled family");
}

}  // namespace rold::sim
