//! `Renderer`: MuJoCo's offscreen renderer on a headless EGL context (see `render_shim.c`).

use std::ffi::{c_char, c_int, c_uchar, c_void, CStr};
use std::marker::PhantomData;
use std::ptr::NonNull;
use std::sync::Arc;

use super::{ffi, Data, Model, SimError};

extern "C" {
    fn ks_render_new(model: *const ffi::mjModel, width: c_int, height: c_int, out: *mut *mut c_void) -> *const c_char;
    fn ks_render_camera(renderer: *mut c_void, lookat: *const f64, distance: f64, azimuth: f64, elevation: f64);
    fn ks_render_frame(renderer: *mut c_void, model: *const ffi::mjModel, data: *mut ffi::mjData, rgb: *mut c_uchar);
    fn ks_render_free(renderer: *mut c_void);
}

/// An RGB image, rows top to bottom.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    /// `width × height × 3` bytes.
    pub rgb: Vec<u8>,
}

/// Draws states of one model from a free camera. Holds an OpenGL context, which belongs to the
/// thread that made it: a renderer is neither `Send` nor `Sync`.
pub struct Renderer {
    raw: NonNull<c_void>,
    model: Arc<Model>,
    width: usize,
    height: usize,
    _one_thread: PhantomData<*const ()>,
}

impl Renderer {
    /// A renderer of `width × height` pixels for `model` (at most its offscreen buffer,
    /// 640 × 480 unless the model sets `visual/global offwidth, offheight`).
    pub fn new(model: Arc<Model>, width: usize, height: usize) -> Result<Renderer, SimError> {
        let mut raw = std::ptr::null_mut();
        let (w, h) = (c_int::try_from(width), c_int::try_from(height));
        let (Ok(w), Ok(h)) = (w, h) else { return Err(SimError::Render(format!("{width}x{height} pixels: too large"))) };
        if w <= 0 || h <= 0 {
            return Err(SimError::Render(format!("{width}x{height} pixels: expected a positive size")));
        }
        // SAFETY: the model pointer is valid while `model` lives (we keep it); `raw` is written
        // only on success; the returned message, if any, is a NUL-terminated static buffer.
        let message = unsafe { ks_render_new(model.as_ptr(), w, h, &mut raw) };
        if !message.is_null() {
            // SAFETY: see above; copied before any other renderer call can overwrite it.
            return Err(SimError::Render(unsafe { CStr::from_ptr(message) }.to_string_lossy().into_owned()));
        }
        let raw = NonNull::new(raw).ok_or_else(|| SimError::Render("no renderer and no message".into()))?;
        Ok(Renderer { raw, model, width, height, _one_thread: PhantomData })
    }

    /// Points the camera at `lookat` from `distance` (m), `azimuth` and `elevation` (degrees).
    pub fn look_at(&mut self, lookat: [f64; 3], distance: f64, azimuth: f64, elevation: f64) {
        // SAFETY: `raw` is a live renderer; `lookat` holds the 3 values the shim reads.
        unsafe { ks_render_camera(self.raw.as_ptr(), lookat.as_ptr(), distance, azimuth, elevation) }
    }

    /// Draws `data`'s current state (its positions as of the last `step` or `forward`).
    pub fn render(&mut self, data: &mut Data) -> Result<Image, SimError> {
        if !Arc::ptr_eq(data.model(), &self.model) {
            return Err(SimError::Render("the state belongs to another model than the renderer's".into()));
        }
        let mut rgb = vec![0u8; self.width * self.height * 3];
        // SAFETY: the renderer, model and data are live and of the same model (checked above);
        // `rgb` holds width × height × 3 bytes, what the shim's mjr_readPixels writes.
        unsafe { ks_render_frame(self.raw.as_ptr(), self.model.as_ptr(), data.as_mut_ptr(), rgb.as_mut_ptr()) };
        // OpenGL reads rows bottom to top.
        let row = self.width * 3;
        let mut flipped = vec![0u8; rgb.len()];
        for (y, line) in rgb.chunks_exact(row).enumerate() {
            flipped[(self.height - 1 - y) * row..(self.height - y) * row].copy_from_slice(line);
        }
        Ok(Image { width: self.width, height: self.height, rgb: flipped })
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // SAFETY: `raw` came from ks_render_new and is freed once, here.
        unsafe { ks_render_free(self.raw.as_ptr()) }
    }
}
