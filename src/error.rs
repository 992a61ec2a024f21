//! The core error type. One variant per kind of failure, carrying the data a message needs.
//! No C types here: `ffi::status` maps each variant to an `LmStatus`.

use std::fmt;

/// Which geometric element a mesh error refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Element {
    Position,
    Uv,
    Normal,
    Point,
}

impl Element {
    fn name(self) -> &'static str {
        match self {
            Element::Position => "positions",
            Element::Uv => "uvs",
            Element::Normal => "normals",
            Element::Point => "points",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum Error {
    /// The mesh has no vertices or no triangles.
    EmptyMesh { vertices: usize, triangles: usize },
    /// `triangles[triangle]` corner `corner` references a vertex that does not exist.
    IndexOutOfRange { triangle: usize, corner: usize, index: u32, vertex_count: usize },
    /// A triangle uses the same vertex twice.
    RepeatedIndex { triangle: usize, index: u32 },
    /// A coordinate is NaN or infinite.
    NonFinite { element: Element, index: usize, component: usize },
    /// An attribute array has the wrong length.
    AttributeLength { element: Element, len: usize, expected: usize },
    /// More vertices or triangles than 32-bit indices can address.
    TooLarge { what: &'static str, count: usize },
    /// An argument or option value is not acceptable.
    InvalidArgument(String),
    /// The stage needs a manifold mesh and this one is not.
    NotManifold(String),
    /// A file could not be read or written.
    Io { path: String, message: String },
    /// A file's contents are malformed; `location` names the line or element.
    Parse { path: String, location: String, message: String },
    /// The progress callback asked to stop.
    Cancelled,
    /// A caller-sized allocation failed.
    OutOfMemory(String),
    /// The request is valid but not supported (format variant, newer options struct).
    Unsupported(String),
    /// A texture atlas is unusable: wrong count, outside [0, 1]^2, degenerate or overlapping.
    InvalidAtlas(String),
    /// An options struct's `validate()` refused a field (front ends name the field their way).
    Option(crate::options::OptionError),
}

pub type Result<T> = std::result::Result<T, Error>;

/// Err(OutOfMemory) when `bytes` (the peak of a computation's buffers, sized by a caller's
/// request) cannot be allocated now: tried with `try_reserve_exact` and released. Rust aborts
/// when a later infallible allocation fails, so a request this machine cannot hold is refused
/// up front (issue 20: a 32768 x 32768 bake aborted with "memory allocation failed").
pub fn ensure_allocatable(bytes: usize, what: &str) -> Result<()> {
    let mut probe: Vec<u8> = Vec::new();
    probe.try_reserve_exact(bytes).map_err(|_| {
        Error::OutOfMemory(format!("{what} needs about {bytes} bytes, which cannot be allocated"))
    })
}

/// `len` zero bytes, allocated fallibly: Err(OutOfMemory) naming `what` when they cannot be
/// had (a decoder's buffer sized by a file's header). The zeros come from the allocator
/// (`alloc_zeroed`, fresh pages from the system for large sizes), so a buffer a truncated file
/// never fills costs no memory: writing zeros into a 1 GiB buffer per fuzzed header took the
/// fuzzer past its 2 GiB resident limit.
pub fn zeroed_bytes(len: usize, what: &str) -> Result<Vec<u8>> {
    if len == 0 {
        return Ok(Vec::new());
    }
    let failed = || Error::OutOfMemory(format!("{what}: {len} bytes"));
    let layout = std::alloc::Layout::array::<u8>(len).map_err(|_| failed())?;
    // SAFETY: the layout has a nonzero size; a non-null block from the global allocator with
    // the layout of `len` bytes, all zero (initialised), is what Vec<u8>::from_raw_parts takes
    // with length and capacity `len`.
    unsafe {
        let block = std::alloc::alloc_zeroed(layout);
        if block.is_null() {
            return Err(failed());
        }
        Ok(Vec::from_raw_parts(block, len, len))
    }
}

const AXES: [&str; 3] = ["x", "y", "z"];

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::EmptyMesh { vertices, triangles } => write!(
                f,
                "mesh is empty ({vertices} vertices, {triangles} triangles); at least one triangle is required"
            ),
            Error::IndexOutOfRange { triangle, corner, index, vertex_count } => write!(
                f,
                "triangles[{triangle}] corner {corner} references vertex {index}, vertex_count is {vertex_count}"
            ),
            Error::RepeatedIndex { triangle, index } => {
                write!(f, "triangles[{triangle}] uses vertex {index} more than once")
            }
            Error::NonFinite { element, index, component } => {
                let axis = if matches!(element, Element::Uv) {
                    ["u", "v", "?"][(*component).min(2)]
                } else {
                    AXES[(*component).min(2)]
                };
                write!(f, "{}[{index}].{axis} is not finite (NaN or Inf)", element.name())
            }
            Error::AttributeLength { element, len, expected } => {
                write!(f, "{} has {len} entries, expected {expected} (one per vertex)", element.name())
            }
            Error::TooLarge { what, count } => {
                write!(f, "{what} count {count} exceeds the 32-bit index limit {}", u32::MAX)
            }
            Error::InvalidArgument(m) | Error::NotManifold(m) | Error::InvalidAtlas(m) => f.write_str(m),
            Error::Io { path, message } => write!(f, "{path}: {message}"),
            Error::Parse { path, location, message } => write!(f, "{path}: {location}: {message}"),
            Error::Cancelled => f.write_str("cancelled by the progress callback"),
            Error::OutOfMemory(m) => write!(f, "out of memory: {m}"),
            Error::Unsupported(m) => f.write_str(m),
            Error::Option(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for Error {}

impl From<crate::options::OptionError> for Error {
    fn from(e: crate::options::OptionError) -> Error {
        Error::Option(e)
    }
}
