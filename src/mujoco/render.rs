//! MuJoCo's own renderer, offscreen: a scene and a GL context for one model
//! (`mjv_makeScene`, `mjr_makeContext` on the headless EGL context of [`super::egl`]), a
//! tracking camera on the root body, and frames read back as RGB rows top to bottom.

use std::sync::Arc;

use super::egl::{EglError, GlContext};
use super::{sys, Data, Model};

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(transparent)]
    Egl(#[from] EglError),
    #[error("a {width}×{height} frame does not fit the model's offscreen buffer ({max_w}×{max_h}, MJCF <visual><global offwidth offheight>); ask for at most that")]
    TooLarge {
        width: usize,
        height: usize,
        max_w: usize,
        max_h: usize,
    },
    #[error("MuJoCo could not make its offscreen framebuffer ({0}); the GL driver lacks framebuffer objects")]
    NoOffscreen(&'static str),
}

/// Where the camera looks from: a tracking camera on body `track_body`.
#[derive(Clone, Copy, Debug)]
pub struct CameraSpec {
    pub track_body: usize,
    pub distance: f64,
    pub elevation: f64,
    pub azimuth: f64,
}

/// A renderer of one model's frames at a fixed size.
pub struct Renderer {
    model: Arc<Model>,
    // boxed: MuJoCo keeps pointers into neither, but both are large
    scene: Box<sys::mjvScene>,
    context: Box<sys::mjrContext>,
    camera: sys::mjvCamera,
    option: sys::mjvOption,
    width: usize,
    height: usize,
    // dropped last: the GL objects of `context` belong to it
    _gl: GlContext,
}

impl Renderer {
    pub fn new(
        model: Arc<Model>,
        width: usize,
        height: usize,
        camera: CameraSpec,
    ) -> Result<Self, RenderError> {
        // SAFETY: the model pointer is live for `model`'s lifetime, which `self` holds.
        let global = unsafe { (*model.as_ptr()).vis.global };
        let (max_w, max_h) = (global.offwidth as usize, global.offheight as usize);
        if width == 0 || height == 0 || width > max_w || height > max_h {
            return Err(RenderError::TooLarge {
                width,
                height,
                max_w,
                max_h,
            });
        }
        let gl = GlContext::new()?;
        // SAFETY: zeroed structs are what MuJoCo's default* functions expect to fill; the
        // make* calls allocate inside them and are paired with the free* calls in Drop; the
        // GL context is current on this thread.
        unsafe {
            let mut scene: Box<sys::mjvScene> = Box::new(std::mem::zeroed());
            let mut context: Box<sys::mjrContext> = Box::new(std::mem::zeroed());
            let mut cam: sys::mjvCamera = std::mem::zeroed();
            let mut option: sys::mjvOption = std::mem::zeroed();
            sys::mjv_defaultScene(scene.as_mut());
            sys::mjv_makeScene(model.as_ptr(), scene.as_mut(), 2000);
            sys::mjr_defaultContext(context.as_mut());
            sys::mjr_makeContext(
                model.as_ptr(),
                context.as_mut(),
                sys::mjtFontScale__mjFONTSCALE_150 as i32,
            );
            sys::mjr_setBuffer(sys::mjtFramebuffer__mjFB_OFFSCREEN as i32, context.as_mut());
            if context.currentBuffer != sys::mjtFramebuffer__mjFB_OFFSCREEN as i32 {
                sys::mjr_freeContext(context.as_mut());
                sys::mjv_freeScene(scene.as_mut());
                return Err(RenderError::NoOffscreen("mjr_setBuffer(mjFB_OFFSCREEN)"));
            }
            sys::mjv_defaultCamera(&mut cam);
            cam.type_ = sys::mjtCamera__mjCAMERA_TRACKING as i32;
            cam.trackbodyid = camera.track_body as i32;
            cam.distance = camera.distance;
            cam.elevation = camera.elevation;
            cam.azimuth = camera.azimuth;
            sys::mjv_defaultOption(&mut option);
            Ok(Self {
                model,
                scene,
                context,
                camera: cam,
                option,
                width,
                height,
                _gl: gl,
            })
        }
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Renders `data` (of this renderer's model) into `rgb`: `(height, width, 3)` bytes, the
    /// first row at the top.
    pub fn render(&mut self, data: &Data, rgb: &mut [u8]) {
        assert!(
            Arc::ptr_eq(data.model(), &self.model),
            "data of another model"
        );
        let (w, h) = (self.width, self.height);
        assert_eq!(rgb.len(), w * h * 3, "rgb buffer of (height, width, 3)");
        let viewport = sys::mjrRect {
            left: 0,
            bottom: 0,
            width: w as i32,
            height: h as i32,
        };
        // SAFETY: model, data, scene and context are live and belong together; updateScene
        // only reads `data` (its pointer is mutable in the C signature for caching only);
        // readPixels writes w·h·3 bytes, the length checked above.
        unsafe {
            sys::mjv_updateScene(
                self.model.as_ptr(),
                data.as_ptr(),
                &self.option,
                std::ptr::null(),
                &mut self.camera,
                sys::mjtCatBit__mjCAT_ALL as i32,
                self.scene.as_mut(),
            );
            sys::mjr_render(viewport, self.scene.as_mut(), self.context.as_ref());
            sys::mjr_readPixels(
                rgb.as_mut_ptr(),
                std::ptr::null_mut(),
                viewport,
                self.context.as_ref(),
            );
        }
        // OpenGL's rows run bottom to top
        let row = w * 3;
        for y in 0..h / 2 {
            let (top, bottom) = rgb.split_at_mut((h - 1 - y) * row);
            top[y * row..(y + 1) * row].swap_with_slice(&mut bottom[..row]);
        }
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // SAFETY: made in `new`, freed once, while the GL context is still current.
        unsafe {
            sys::mjr_freeContext(self.context.as_mut());
            sys::mjv_freeScene(self.scene.as_mut());
        }
    }
}
