//! A headless OpenGL context for MuJoCo's renderer: EGL on a device display (Mesa's software
//! device, or a GPU driver's), else Mesa's surfaceless platform — no display, no window;
//! llvmpipe renders on the CPU where there is no GPU — as `MUJOCO_GL=egl` does in MuJoCo's
//! Python bindings. `libEGL.so.1` is opened at run time
//! (global symbols, so MuJoCo's GL loader finds `eglGetProcAddress`): only `render` needs it,
//! and without it `render` fails saying which packages to install.

use std::ffi::c_void;
use std::os::raw::{c_int, c_uint};

use libloading::os::unix::{Library, Symbol, RTLD_GLOBAL, RTLD_NOW};

type EGLDisplay = *mut c_void;
type EGLConfig = *mut c_void;
type EGLContext = *mut c_void;
type EGLSurface = *mut c_void;
type EGLBoolean = c_uint;
type EGLint = c_int;
type EGLenum = c_uint;

const EGL_PLATFORM_SURFACELESS_MESA: EGLenum = 0x31DD;
const EGL_PLATFORM_DEVICE_EXT: EGLenum = 0x313F;
const EGL_SURFACE_TYPE: EGLint = 0x3033;
const EGL_PBUFFER_BIT: EGLint = 0x0001;
const EGL_ALPHA_SIZE: EGLint = 0x3021;
const EGL_NONE: EGLint = 0x3038;
const EGL_RED_SIZE: EGLint = 0x3024;
const EGL_GREEN_SIZE: EGLint = 0x3023;
const EGL_BLUE_SIZE: EGLint = 0x3022;
const EGL_DEPTH_SIZE: EGLint = 0x3025;
const EGL_STENCIL_SIZE: EGLint = 0x3026;
const EGL_RENDERABLE_TYPE: EGLint = 0x3040;
const EGL_OPENGL_BIT: EGLint = 0x0008;
const EGL_OPENGL_API: EGLenum = 0x30A2;

/// What to install when EGL or Mesa is missing.
pub const EGL_PACKAGES: &str = "Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri";

#[derive(Debug, thiserror::Error)]
pub enum EglError {
    #[error("cannot open libEGL.so.1 ({0}); rendering needs EGL and Mesa ({EGL_PACKAGES})")]
    Library(String),
    #[error(
        "EGL: {call} failed (EGL error 0x{code:04x}); rendering needs Mesa's EGL ({EGL_PACKAGES})"
    )]
    Call { call: &'static str, code: EGLint },
}

struct Api {
    get_platform_display: unsafe extern "C" fn(EGLenum, *mut c_void, *const isize) -> EGLDisplay,
    initialize: unsafe extern "C" fn(EGLDisplay, *mut EGLint, *mut EGLint) -> EGLBoolean,
    choose_config: unsafe extern "C" fn(
        EGLDisplay,
        *const EGLint,
        *mut EGLConfig,
        EGLint,
        *mut EGLint,
    ) -> EGLBoolean,
    bind_api: unsafe extern "C" fn(EGLenum) -> EGLBoolean,
    create_context:
        unsafe extern "C" fn(EGLDisplay, EGLConfig, EGLContext, *const EGLint) -> EGLContext,
    make_current:
        unsafe extern "C" fn(EGLDisplay, EGLSurface, EGLSurface, EGLContext) -> EGLBoolean,
    destroy_context: unsafe extern "C" fn(EGLDisplay, EGLContext) -> EGLBoolean,
    terminate: unsafe extern "C" fn(EGLDisplay) -> EGLBoolean,
    get_error: unsafe extern "C" fn() -> EGLint,
    get_proc_address: unsafe extern "C" fn(*const std::os::raw::c_char) -> *mut c_void,
}

/// `eglQueryDevicesEXT` (EGL_EXT_device_enumeration).
type QueryDevices = unsafe extern "C" fn(EGLint, *mut *mut c_void, *mut EGLint) -> EGLBoolean;

/// An EGL display and an OpenGL context, current on the thread that made it.
pub struct GlContext {
    _lib: Library,
    api: Api,
    display: EGLDisplay,
    context: EGLContext,
}

fn sym<T: Copy>(lib: &Library, name: &[u8]) -> Result<T, EglError> {
    // SAFETY: the caller names a symbol of libEGL with the signature `T` of the EGL 1.5 API.
    let s: Symbol<T> = unsafe { lib.get(name) }.map_err(|e| EglError::Library(e.to_string()))?;
    Ok(*s)
}

impl GlContext {
    /// Opens EGL, picks the first device (else surfaceless) display with an OpenGL config,
    /// makes a context on it and makes it current.
    pub fn new() -> Result<Self, EglError> {
        // SAFETY: loading libEGL runs its initialisers, which have no preconditions.
        let lib = unsafe { Library::open(Some("libEGL.so.1"), RTLD_NOW | RTLD_GLOBAL) }
            .map_err(|e| EglError::Library(e.to_string()))?;
        let api = Api {
            get_platform_display: sym(&lib, b"eglGetPlatformDisplay\0")?,
            initialize: sym(&lib, b"eglInitialize\0")?,
            choose_config: sym(&lib, b"eglChooseConfig\0")?,
            bind_api: sym(&lib, b"eglBindAPI\0")?,
            create_context: sym(&lib, b"eglCreateContext\0")?,
            make_current: sym(&lib, b"eglMakeCurrent\0")?,
            destroy_context: sym(&lib, b"eglDestroyContext\0")?,
            terminate: sym(&lib, b"eglTerminate\0")?,
            get_error: sym(&lib, b"eglGetError\0")?,
            get_proc_address: sym(&lib, b"eglGetProcAddress\0")?,
        };
        // SAFETY: EGL calls with valid arguments per the EGL 1.5 specification; every
        // returned handle is checked before use.
        unsafe {
            let fail = |call| EglError::Call {
                call,
                code: (api.get_error)(),
            };
            // the devices first (Mesa lists its software device; a GPU driver its GPUs), as
            // MuJoCo's Python EGL backend does; then Mesa's surfaceless platform
            let mut displays = Vec::new();
            let query = (api.get_proc_address)(c"eglQueryDevicesEXT".as_ptr());
            if !query.is_null() {
                let query: QueryDevices = std::mem::transmute(query);
                let mut devices = [std::ptr::null_mut(); 8];
                let mut n = 0;
                if query(8, devices.as_mut_ptr(), &mut n) != 0 {
                    for &d in &devices[..n.clamp(0, 8) as usize] {
                        displays.push((EGL_PLATFORM_DEVICE_EXT, d));
                    }
                }
            }
            displays.push((EGL_PLATFORM_SURFACELESS_MESA, std::ptr::null_mut()));
            // MuJoCo draws into its own framebuffer objects: the config only has to allow
            // an OpenGL context
            let wanted: [&[EGLint]; 2] = [
                &[
                    EGL_RED_SIZE,
                    8,
                    EGL_GREEN_SIZE,
                    8,
                    EGL_BLUE_SIZE,
                    8,
                    EGL_ALPHA_SIZE,
                    8,
                    EGL_DEPTH_SIZE,
                    24,
                    EGL_STENCIL_SIZE,
                    8,
                    EGL_SURFACE_TYPE,
                    EGL_PBUFFER_BIT,
                    EGL_RENDERABLE_TYPE,
                    EGL_OPENGL_BIT,
                    EGL_NONE,
                ],
                &[EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_NONE],
            ];
            let mut chosen = None;
            'displays: for (platform, native) in displays {
                let display = (api.get_platform_display)(platform, native, std::ptr::null());
                if display.is_null() {
                    continue;
                }
                let (mut major, mut minor) = (0, 0);
                if (api.initialize)(display, &mut major, &mut minor) == 0 {
                    continue;
                }
                for attribs in wanted {
                    let mut config: EGLConfig = std::ptr::null_mut();
                    let mut n = 0;
                    if (api.choose_config)(display, attribs.as_ptr(), &mut config, 1, &mut n) != 0
                        && n >= 1
                    {
                        chosen = Some((display, config));
                        break 'displays;
                    }
                }
                (api.terminate)(display);
            }
            let Some((display, config)) = chosen else {
                return Err(fail(
                    "eglChooseConfig (no EGL device or surfaceless display offers an OpenGL config)",
                ));
            };
            if (api.bind_api)(EGL_OPENGL_API) == 0 {
                (api.terminate)(display);
                return Err(fail("eglBindAPI(OpenGL)"));
            }
            let none = [EGL_NONE];
            let context =
                (api.create_context)(display, config, std::ptr::null_mut(), none.as_ptr());
            if context.is_null() {
                (api.terminate)(display);
                return Err(fail("eglCreateContext"));
            }
            let no_surface = std::ptr::null_mut();
            if (api.make_current)(display, no_surface, no_surface, context) == 0 {
                (api.destroy_context)(display, context);
                (api.terminate)(display);
                return Err(fail("eglMakeCurrent (surfaceless)"));
            }
            Ok(Self {
                _lib: lib,
                api,
                display,
                context,
            })
        }
    }
}

impl Drop for GlContext {
    fn drop(&mut self) {
        // SAFETY: display and context were made by `new` and are released once, here.
        unsafe {
            let none = std::ptr::null_mut();
            (self.api.make_current)(self.display, none, none, none);
            (self.api.destroy_context)(self.display, self.context);
            (self.api.terminate)(self.display);
        }
    }
}
