#include "rold/sim/renderer.h"

#include <GL/osmesa.h>

#include <cstring>
#include <memory>

namespace rold::sim {

namespace {

// One OSMesa context per thread, shared by that thread's renderers: the first MuJoCo
// context made in a fresh GL context costs ~0.2 s (llvmpipe set-up), later ones ~5 ms.
struct GlContext {
  OSMesaContext gl = nullptr;
  std::vector<uint8_t> buffer = std::vector<uint8_t>(64 * 64 * 4);  // default framebuffer (we draw offscreen)
  ~GlContext();
};

GlContext::~GlContext() {
  std::lock_guard<std::recursive_mutex> lock(setup_mutex());
  if (gl) OSMesaDestroyContext(gl);
}

std::shared_ptr<GlContext> thread_gl_context() {
  thread_local std::shared_ptr<GlContext> ctx;
  if (!ctx) {
    auto c = std::make_shared<GlContext>();
    c->gl = OSMesaCreateContextExt(OSMESA_RGBA, 24, 8, 0, nullptr);
    if (!c->gl) return nullptr;
    ctx = c;
  }
  return ctx;
}

}  // namespace

std::recursive_mutex& setup_mutex() {
  static std::recursive_mutex m;
  return m;
}

struct Renderer::Impl {
  std::shared_ptr<GlContext> shared;
  OSMesaContext gl = nullptr;
  int max_w = 0, max_h = 0;
  mjvScene scene;
  mjvOption option;
  mjrContext context;
  std::vector<uint8_t> flipped;
  bool made = false;

  Status make_current() {
    if (!OSMesaMakeCurrent(gl, shared->buffer.data(), GL_UNSIGNED_BYTE, 64, 64))
      return internal_error("OSMesaMakeCurrent failed");
    return {};
  }
};

Result<std::unique_ptr<Renderer>> Renderer::create(const mjModel* m, int max_width, int max_height) {
  if (max_width <= 0 || max_height <= 0) return invalid_argument("renderer size must be positive");
  if (m->vis.global.offwidth < max_width || m->vis.global.offheight < max_height)
    return invalid_argument("model's offscreen buffer is smaller than the requested images");
  std::lock_guard<std::recursive_mutex> lock(setup_mutex());
  std::unique_ptr<Renderer> r(new Renderer());
  r->impl_ = std::make_unique<Impl>();
  Impl& p = *r->impl_;
  p.max_w = max_width;
  p.max_h = max_height;
  p.shared = thread_gl_context();
  if (!p.shared) return internal_error("OSMesaCreateContextExt failed (no software GL?)");
  p.gl = p.shared->gl;
  ROLD_RETURN_IF_ERROR(p.make_current());
  mjv_defaultScene(&p.scene);
  mjv_defaultOption(&p.option);
  mjr_defaultContext(&p.context);
  mjv_makeScene(m, &p.scene, 2000);
  mjr_makeContext(m, &p.context, mjFONTSCALE_50);  // smallest font: we draw no text
  mjr_setBuffer(mjFB_OFFSCREEN, &p.context);
  if (p.context.currentBuffer != mjFB_OFFSCREEN) return internal_error("offscreen framebuffer not available");
  p.made = true;
  return r;
}

Renderer::~Renderer() {
  if (!impl_) return;
  std::lock_guard<std::recursive_mutex> lock(setup_mutex());
  if (impl_->made) {
    (void)impl_->make_current();
    mjr_freeContext(&impl_->context);
    mjv_freeScene(&impl_->scene);
  }
}

Status Renderer::render(const mjModel* m, mjData* d, int camera_id, int width, int height, Image* out) {
  Impl& p = *impl_;
  if (width > p.max_w || height > p.max_h || width <= 0 || height <= 0)
    return invalid_argument("image size outside the renderer's buffer");
  if (camera_id < 0 || camera_id >= m->ncam) return invalid_argument("no such camera");
  // Under the setup lock too (renderer.h: llvmpipe's shared screen); its cost is in docs/sim.md.
  std::lock_guard<std::recursive_mutex> lock(setup_mutex());
  ROLD_RETURN_IF_ERROR(p.make_current());
  mjr_setBuffer(mjFB_OFFSCREEN, &p.context);
  mjvCamera cam;
  mjv_defaultCamera(&cam);
  cam.type = mjCAMERA_FIXED;
  cam.fixedcamid = camera_id;
  mjv_updateScene(m, d, &p.option, nullptr, &cam, mjCAT_ALL, &p.scene);
  const mjrRect viewport = {0, 0, width, height};
  mjr_render(viewport, &p.scene, &p.context);
  const size_t row = static_cast<size_t>(width) * 3;
  p.flipped.resize(row * height);
  mjr_readPixels(p.flipped.data(), nullptr, viewport, &p.context);
  out->width = width;
  out->height = height;
  out->rgb.resize(row * height);
  for (int y = 0; y < height; ++y)  // GL rows are bottom-up
    std::memcpy(out->rgb.data() + row * y, p.flipped.data() + row * (height - 1 - y), row);
  return {};
}

}  // namespace rold::sim
