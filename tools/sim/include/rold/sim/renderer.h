// Offscreen CPU rendering of a MuJoCo model with OSMesa (one GL context per thread, shared
// by the thread's renderers; a renderer must be used on the thread that created it).
// Images are returned top row first, RGB, height x width x 3.
#pragma once

#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

#include <mujoco/mujoco.h>

#include "rold/shards/status.h"

namespace rold::sim {

struct Image {
  int height = 0, width = 0;
  std::vector<uint8_t> rgb;  // height * width * 3, row-major, top row first
};

// Held while a model is compiled (mj_loadXML), while a renderer's GL context and objects are
// made or freed, and while it renders. Neither MuJoCo 2.2's compiler nor Mesa's context set-up
// is documented as safe to run on several threads at once, and a 2-worker `rold sim generate`
// crashed (twice in about 20 CI runs, never locally) right when both workers set up their next
// subset; with set-up locked it still crashed inside libOSMesa when one thread uploaded a
// texture while another read pixels (llvmpipe's screen is shared by every context). Stepping
// runs without it.
std::recursive_mutex& setup_mutex();  // recursive: a failed create destroys its renderer under it

class Renderer {
 public:
  // A context able to render images up to max_width x max_height of model m (which must
  // declare at least that offscreen size). The model must outlive the renderer.
  static Result<std::unique_ptr<Renderer>> create(const mjModel* m, int max_width, int max_height);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // Renders fixed camera camera_id at the given size into *out.
  Status render(const mjModel* m, mjData* d, int camera_id, int width, int height, Image* out);

 private:
  Renderer() = default;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rold::sim
