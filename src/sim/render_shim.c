// MuJoCo's offscreen renderer on a headless EGL context, behind four plain functions for
// src/sim/render.rs. Compiled by build.rs against the headers of the MuJoCo backend being built
// (its mjvScene, mjvCamera, mjvOption and mjrContext layouts differ between releases, so they
// stay on this side) and against EGL (Debian's libegl-dev; Mesa's llvmpipe renders where there
// is no GPU).
#include <EGL/egl.h>
#include <EGL/eglext.h>
#include <mujoco/mujoco.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
  EGLDisplay display;
  EGLContext context;
  mjvScene scene;
  mjvCamera camera;
  mjvOption option;
  mjrContext context_gl;
  int width, height;
} ks_renderer;

static char ks_error[512];

static const char* fail(const char* what) {
  snprintf(ks_error, sizeof ks_error, "%s (EGL error 0x%x)", what, eglGetError());
  return ks_error;
}

// A display with no window system: Mesa's surfaceless platform where EGL offers it, else the
// default display (a GPU driver's, or Mesa's with EGL_PLATFORM=surfaceless).
static EGLDisplay headless_display(void) {
  const char* extensions = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
  if (extensions && strstr(extensions, "EGL_MESA_platform_surfaceless")) {
    PFNEGLGETPLATFORMDISPLAYEXTPROC get_platform_display =
        (PFNEGLGETPLATFORMDISPLAYEXTPROC)eglGetProcAddress("eglGetPlatformDisplayEXT");
    if (get_platform_display) {
      EGLDisplay display = get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, NULL);
      if (display != EGL_NO_DISPLAY) return display;
    }
  }
  return eglGetDisplay(EGL_DEFAULT_DISPLAY);
}

// Makes a renderer of width × height pixels (at most the model's offscreen buffer,
// visual/global offwidth × offheight). On failure returns a message and leaves *out NULL.
const char* ks_render_new(const mjModel* model, int width, int height, ks_renderer** out) {
  *out = NULL;
  if (width > model->vis.global.offwidth || height > model->vis.global.offheight) {
    snprintf(ks_error, sizeof ks_error, "%dx%d pixels asked, but the model's offscreen buffer is %dx%d (visual/global offwidth, offheight)",
             width, height, model->vis.global.offwidth, model->vis.global.offheight);
    return ks_error;
  }
  EGLDisplay display = headless_display();
  if (display == EGL_NO_DISPLAY) return fail("no EGL display");
  EGLint major, minor;
  if (!eglInitialize(display, &major, &minor)) return fail("eglInitialize failed (are libegl1 and libegl-mesa0 installed?)");
  const EGLint attributes[] = {EGL_RED_SIZE, 8, EGL_GREEN_SIZE, 8, EGL_BLUE_SIZE, 8, EGL_ALPHA_SIZE, 8, EGL_DEPTH_SIZE, 24,
                               EGL_STENCIL_SIZE, 8, EGL_COLOR_BUFFER_TYPE, EGL_RGB_BUFFER, EGL_SURFACE_TYPE, EGL_PBUFFER_BIT,
                               EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_NONE};
  EGLConfig config;
  EGLint configs = 0;
  if (!eglChooseConfig(display, attributes, &config, 1, &configs) || configs < 1) {
    eglTerminate(display);
    return fail("no EGL configuration for desktop OpenGL with RGBA8, depth 24 and stencil 8");
  }
  if (!eglBindAPI(EGL_OPENGL_API)) {
    eglTerminate(display);
    return fail("eglBindAPI(EGL_OPENGL_API) failed");
  }
  EGLContext context = eglCreateContext(display, config, EGL_NO_CONTEXT, NULL);
  if (context == EGL_NO_CONTEXT) {
    eglTerminate(display);
    return fail("eglCreateContext failed");
  }
  // No surface: MuJoCo draws into its own offscreen framebuffer.
  if (!eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, context)) {
    eglDestroyContext(display, context);
    eglTerminate(display);
    return fail("eglMakeCurrent without a surface failed (EGL_KHR_surfaceless_context missing?)");
  }
  ks_renderer* r = calloc(1, sizeof *r);
  if (!r) return "out of memory";
  r->display = display;
  r->context = context;
  r->width = width;
  r->height = height;
  mjv_defaultCamera(&r->camera);
  mjv_defaultOption(&r->option);
  mjv_defaultScene(&r->scene);
  mjr_defaultContext(&r->context_gl);
  mjv_makeScene(model, &r->scene, 2000);
  mjr_makeContext(model, &r->context_gl, mjFONTSCALE_100);
  mjr_setBuffer(mjFB_OFFSCREEN, &r->context_gl);
  if (r->context_gl.currentBuffer != mjFB_OFFSCREEN) {
    mjr_freeContext(&r->context_gl);
    mjv_freeScene(&r->scene);
    eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    eglDestroyContext(display, context);
    eglTerminate(display);
    free(r);
    return "MuJoCo's offscreen framebuffer is not available on this OpenGL context";
  }
  *out = r;
  return NULL;
}

// Points the free camera at `lookat` from `distance`, `azimuth` and `elevation` (degrees).
void ks_render_camera(ks_renderer* r, const double lookat[3], double distance, double azimuth, double elevation) {
  r->camera.type = mjCAMERA_FREE;
  for (int i = 0; i < 3; i++) r->camera.lookat[i] = lookat[i];
  r->camera.distance = distance;
  r->camera.azimuth = azimuth;
  r->camera.elevation = elevation;
}

// Draws the state in `data` into `rgb` (width × height × 3 bytes, rows bottom to top, as
// OpenGL reads them). The context must be current on the calling thread (it is made current
// on the thread that made it; render.rs keeps a renderer on one thread).
void ks_render_frame(ks_renderer* r, const mjModel* model, mjData* data, unsigned char* rgb) {
  eglMakeCurrent(r->display, EGL_NO_SURFACE, EGL_NO_SURFACE, r->context);
  mjrRect viewport = {0, 0, r->width, r->height};
  mjv_updateScene(model, data, &r->option, NULL, &r->camera, mjCAT_ALL, &r->scene);
  mjr_render(viewport, &r->scene, &r->context_gl);
  mjr_readPixels(rgb, NULL, viewport, &r->context_gl);
}

void ks_render_free(ks_renderer* r) {
  if (!r) return;
  eglMakeCurrent(r->display, EGL_NO_SURFACE, EGL_NO_SURFACE, r->context);
  mjr_freeContext(&r->context_gl);
  mjv_freeScene(&r->scene);
  eglMakeCurrent(r->display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
  eglDestroyContext(r->display, r->context);
  // The display stays initialised: EGL shares one per process among renderers.
  free(r);
}
