// layermesh.hpp: a header-only C++17 wrapper over the C ABI in layermesh.h.
//
// Conventions (docs/cpp.md explains them with examples):
// - Handles (lm::Mesh, lm::Param, lm::Skeleton, lm::Motion, lm::Skin, lm::Detail, lm::Atlas)
//   are move-only RAII owners of one C handle; the destructor calls lm_*_destroy. An empty
//   handle (default-constructed or moved from) holds NULL. get() gives the C pointer for any
//   C function this header does not wrap; release() hands ownership back to C code.
// - Every fallible operation exists twice:
//     lm::try_X(...) / h.try_X(...)  returns lm::Result<T> and never throws for a library
//                                    failure (usable with -fno-exceptions);
//     lm::X(...) / h.X(...)          returns T and throws lm::Error (LmStatus + message) on
//                                    failure; only declared when exceptions are enabled.
//   Error messages are copied from lm_last_error_message() on failure only.
// - Options are the C structs with their C defaults: lm::MetroOptions{} equals
//   lm_metro_options_default(), and so on; all C fields are public and named as in C.
// - Progress: any callable taking a float fraction in [0, 1]. Returning void never cancels;
//   returning bool (or an integer) cancels when true (non-zero), as in C. An exception thrown
//   by the callable cancels the C call and is rethrown from the calling function (by both
//   the throwing and the try_ forms: it is the caller's own exception).
// - Arrays are lm::Span<T> (pointer + count; from a C array, std::vector, std::array or any
//   contiguous container): inputs are borrowed for the call, outputs are caller-allocated with
//   the size the count functions give. The wrapper allocates nothing and copies no array: it
//   forwards pointers, counts and strides to the C functions.
#ifndef LAYERMESH_HPP
#define LAYERMESH_HPP

#include <layermesh.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <type_traits>
#include <utility>

#if defined(__cpp_exceptions) || defined(__EXCEPTIONS) || defined(_CPPUNWIND)
#  define LM_HPP_EXCEPTIONS 1
#  include <exception>
#else
#  define LM_HPP_EXCEPTIONS 0
#endif

#if __cplusplus < 201703L && !(defined(_MSVC_LANG) && _MSVC_LANG >= 201703L)
#  error "layermesh.hpp needs C++17"
#endif

namespace lm {

// ---------------------------------------------------------------------------------------------
// Spans
// ---------------------------------------------------------------------------------------------

/// A non-owning view of `size()` contiguous T (std::span's subset, for C++17).
template <class T>
class Span {
 public:
  using element_type = T;
  constexpr Span() noexcept = default;
  constexpr Span(T* data, std::size_t size) noexcept : data_(data), size_(size) {}
  template <std::size_t N>
  constexpr Span(T (&array)[N]) noexcept : data_(array), size_(N) {}
  /// Any contiguous container with data() and size() (std::vector, std::array, std::string,
  /// another Span), including Span<const T> from a container of T.
  template <class C,
            class = std::enable_if_t<
                !std::is_array_v<std::remove_reference_t<C>> &&
                std::is_convertible_v<decltype(std::declval<C&>().data()), T*> &&
                std::is_convertible_v<decltype(std::declval<C&>().size()), std::size_t>>>
  constexpr Span(C& container) noexcept : data_(container.data()), size_(container.size()) {}
  template <class U, class = std::enable_if_t<std::is_convertible_v<U (*)[], T (*)[]>>>
  constexpr Span(const Span<U>& other) noexcept : data_(other.data()), size_(other.size()) {}

  constexpr T* data() const noexcept { return data_; }
  constexpr std::size_t size() const noexcept { return size_; }
  constexpr bool empty() const noexcept { return size_ == 0; }
  constexpr T& operator[](std::size_t i) const noexcept { return data_[i]; }
  constexpr T* begin() const noexcept { return data_; }
  constexpr T* end() const noexcept { return data_ + size_; }

 private:
  T* data_ = nullptr;
  std::size_t size_ = 0;
};

// ---------------------------------------------------------------------------------------------
// Errors and results
// ---------------------------------------------------------------------------------------------

/// The name of a status code ("LM_STATUS_INVALID_MESH", ...).
inline const char* status_name(LmStatus status) noexcept { return lm_status_name(status); }

#if LM_HPP_EXCEPTIONS
/// A failed layermesh call: its LmStatus and lm_last_error_message() at the time.
class Error : public std::exception {
 public:
  Error(LmStatus status, std::string message) : status_(status), message_(std::move(message)) {}
  LmStatus status() const noexcept { return status_; }
  const char* status_name() const noexcept { return lm_status_name(status_); }
  const std::string& message() const noexcept { return message_; }
  const char* what() const noexcept override { return message_.c_str(); }

 private:
  LmStatus status_;
  std::string message_;
};
#endif

namespace detail {
[[noreturn]] inline void fail(LmStatus status, const std::string& message) {
#if LM_HPP_EXCEPTIONS
  throw Error(status, message);
#else
  (void)status;
  (void)message;
  std::abort();  // value() of a failed Result without exceptions: check ok() first.
#endif
}
}  // namespace detail

/// Either a T or a failure (status + message). Never throws for a library failure;
/// value() on a failure throws lm::Error (aborts when built without exceptions).
template <class T>
class [[nodiscard]] Result {
 public:
  Result(T value) noexcept(std::is_nothrow_move_constructible_v<T>) : value_(std::move(value)) {}
  /// The failure of the last lm_* call on this thread (its message).
  static Result failure(LmStatus status) { return failure(status, lm_last_error_message()); }
  /// A failure the wrapper detects itself (a span too small for the C call).
  static Result failure(LmStatus status, std::string message) {
    Result r{T()};
    r.status_ = status;
    r.message_ = std::move(message);
    return r;
  }
  bool ok() const noexcept { return status_ == LM_STATUS_OK; }
  explicit operator bool() const noexcept { return ok(); }
  LmStatus status() const noexcept { return status_; }
  /// lm_last_error_message() of the failed call (empty on success).
  const std::string& message() const noexcept { return message_; }
  T& value() & {
    if (!ok()) detail::fail(status_, message_);
    return value_;
  }
  const T& value() const& {
    if (!ok()) detail::fail(status_, message_);
    return value_;
  }
  T&& value() && {
    if (!ok()) detail::fail(status_, message_);
    return std::move(value_);
  }
  /// Unchecked access (the value is default-constructed after a failure).
  T& operator*() & noexcept { return value_; }
  const T& operator*() const& noexcept { return value_; }
  T&& operator*() && noexcept { return std::move(value_); }
  T* operator->() noexcept { return &value_; }
  const T* operator->() const noexcept { return &value_; }

 private:
  T value_;
  LmStatus status_ = LM_STATUS_OK;
  std::string message_;
};

template <>
class [[nodiscard]] Result<void> {
 public:
  Result() noexcept = default;
  static Result failure(LmStatus status) { return failure(status, lm_last_error_message()); }
  static Result failure(LmStatus status, std::string message) {
    Result r;
    r.status_ = status;
    r.message_ = std::move(message);
    return r;
  }
  bool ok() const noexcept { return status_ == LM_STATUS_OK; }
  explicit operator bool() const noexcept { return ok(); }
  LmStatus status() const noexcept { return status_; }
  const std::string& message() const noexcept { return message_; }
  void value() const {
    if (!ok()) detail::fail(status_, message_);
  }

 private:
  LmStatus status_ = LM_STATUS_OK;
  std::string message_;
};

namespace detail {
template <class T>
Result<T> make(LmStatus status, T&& value) {
  if (status != LM_STATUS_OK) return Result<T>::failure(status);
  return Result<T>(std::forward<T>(value));
}
inline Result<void> make(LmStatus status) {
  if (status != LM_STATUS_OK) return Result<void>::failure(status);
  return Result<void>();
}
template <class R>
R report_init() noexcept {
  R r{};
  r.size = static_cast<uint32_t>(sizeof(R));
  return r;
}

// ---------------------------------------------------------------------------------------------
// Progress: any callable to the C callback
// ---------------------------------------------------------------------------------------------

/// The "no callable" progress argument: leaves the options' own C progress field in place.
struct NoProgress {};

template <class F>
struct ProgressBox {
  F* callable;
#if LM_HPP_EXCEPTIONS
  std::exception_ptr error;
#endif
};

template <class F>
int progress_trampoline(void* user, float fraction) noexcept {
  auto* box = static_cast<ProgressBox<F>*>(user);
#if LM_HPP_EXCEPTIONS
  try {
#endif
    using R = decltype((*box->callable)(fraction));
    if constexpr (std::is_void_v<R>) {
      (*box->callable)(fraction);
      return 0;
    } else {
      return static_cast<bool>((*box->callable)(fraction)) ? 1 : 0;
    }
#if LM_HPP_EXCEPTIONS
  } catch (...) {
    box->error = std::current_exception();
    return 1;  // cancel; the exception is rethrown once the C call has returned
  }
#endif
}

/// Runs `call(LmProgressFn, void*)` with `progress` bound to the C callback (or NULL/NULL
/// for NoProgress), then rethrows an exception the callable threw.
template <class F, class Call>
LmStatus with_progress(F& progress, Call&& call) {
  using D = std::decay_t<F>;
  if constexpr (std::is_same_v<D, NoProgress>) {
    (void)progress;
    return call(static_cast<LmProgressFn>(nullptr), static_cast<void*>(nullptr));
  } else {
    static_assert(std::is_invocable_v<F&, float>, "progress must be callable with a float fraction");
    ProgressBox<std::remove_reference_t<F>> box{&progress
#if LM_HPP_EXCEPTIONS
                                                ,
                                                nullptr
#endif
    };
    LmStatus s = call(&progress_trampoline<std::remove_reference_t<F>>, static_cast<void*>(&box));
#if LM_HPP_EXCEPTIONS
    if (box.error) std::rethrow_exception(box.error);
#endif
    return s;
  }
}

/// For options structs carrying `progress` / `progress_user`: passes the caller's options as
/// they are without a callable, else a stack copy with the callable bound.
template <class Options, class F, class Call>
LmStatus with_progress_options(const Options& options, F& progress, Call&& call) {
  if constexpr (std::is_same_v<std::decay_t<F>, NoProgress>) {
    (void)progress;
    return call(&options);
  } else {
    return with_progress(progress, [&](LmProgressFn fn, void* user) {
      Options bound = options;
      bound.progress = fn;
      bound.progress_user = user;
      return call(&bound);
    });
  }
}

// ---------------------------------------------------------------------------------------------
// Handles
// ---------------------------------------------------------------------------------------------

template <class T, void (*Destroy)(T*)>
class Handle {
 public:
  using c_type = T;
  Handle() noexcept = default;
  /// Takes ownership of a C handle (may be NULL).
  explicit Handle(T* handle) noexcept : p_(handle) {}
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  Handle(Handle&& other) noexcept : p_(other.p_) { other.p_ = nullptr; }
  Handle& operator=(Handle&& other) noexcept {
    if (this != &other) {
      Destroy(p_);
      p_ = other.p_;
      other.p_ = nullptr;
    }
    return *this;
  }
  ~Handle() { Destroy(p_); }
  T* get() const noexcept { return p_; }
  /// Gives up ownership: the caller must lm_*_destroy the result.
  T* release() noexcept {
    T* p = p_;
    p_ = nullptr;
    return p;
  }
  void reset(T* handle = nullptr) noexcept {
    Destroy(p_);
    p_ = handle;
  }
  explicit operator bool() const noexcept { return p_ != nullptr; }

 private:
  T* p_ = nullptr;
};
}  // namespace detail

using detail::NoProgress;

// ---------------------------------------------------------------------------------------------
// Options with the C defaults
// ---------------------------------------------------------------------------------------------

struct MetroOptions : LmMetroOptions {
  MetroOptions() noexcept : LmMetroOptions(lm_metro_options_default()) {}
};
struct ParamOptions : LmParamOptions {
  ParamOptions() noexcept : LmParamOptions(lm_param_options_default()) {}
};
struct ParamCheckOptions : LmParamCheckOptions {
  ParamCheckOptions() noexcept : LmParamCheckOptions(lm_param_check_options_default()) {}
};
struct SimplifyOptions : LmSimplifyOptions {
  SimplifyOptions() noexcept : LmSimplifyOptions(lm_simplify_options_default()) {}
};
struct FitOptions : LmFitOptions {
  FitOptions() noexcept : LmFitOptions(lm_fit_options_default()) {}
};
struct AtlasOptions : LmAtlasOptions {
  AtlasOptions() noexcept : LmAtlasOptions(lm_atlas_options_default()) {}
};
struct BakeOptions : LmBakeOptions {
  BakeOptions() noexcept : LmBakeOptions(lm_bake_options_default()) {}
};

// The C functions take the C structs: the derived structs add no member, so passing a pointer to
// the base is the same object.
static_assert(sizeof(MetroOptions) == sizeof(LmMetroOptions), "MetroOptions adds no member");
static_assert(sizeof(SimplifyOptions) == sizeof(LmSimplifyOptions), "SimplifyOptions adds no member");

// ---------------------------------------------------------------------------------------------
// Mesh
// ---------------------------------------------------------------------------------------------

class Mesh;
class Param;

/// An immutable triangle mesh (LmMesh).
class Mesh : public detail::Handle<LmMesh, &lm_mesh_destroy> {
 public:
  using Handle::Handle;

  /// lm_mesh_create: `vertex_count` float3 records `stride_bytes` apart (0 = packed) starting
  /// at `positions` (e.g. OpenMesh's mesh.points(), stride sizeof(Point)), and
  /// 3 * triangle_count indices. Both are copied once by the library.
  static Result<Mesh> try_create(const float* positions, std::size_t vertex_count, std::size_t stride_bytes,
                                 Span<const uint32_t> triangle_indices) {
    if (triangle_indices.size() % 3 != 0) {
      return Result<Mesh>::failure(LM_STATUS_INVALID_ARGUMENT,
                                   "lm::Mesh::create: triangle_indices has " + std::to_string(triangle_indices.size()) +
                                       " entries, not a multiple of 3");
    }
    LmMesh* m = nullptr;
    const LmStatus s = lm_mesh_create(positions, vertex_count, stride_bytes, triangle_indices.data(),
                                      triangle_indices.size() / 3, &m);
    return detail::make(s, Mesh(m));
  }
  /// Packed xyz positions (3 floats per vertex).
  static Result<Mesh> try_create(Span<const float> xyz, Span<const uint32_t> triangle_indices) {
    return try_create(xyz.data(), xyz.size() / 3, 0, triangle_indices);
  }
  static Result<Mesh> try_load(const char* path) {
    LmMesh* m = nullptr;
    const LmStatus s = lm_mesh_load(path, &m);
    return detail::make(s, Mesh(m));
  }
  static Result<Mesh> try_load(const std::string& path) { return try_load(path.c_str()); }

  std::size_t vertex_count() const noexcept { return lm_mesh_vertex_count(get()); }
  std::size_t triangle_count() const noexcept { return lm_mesh_triangle_count(get()); }
  bool has_uvs() const noexcept { return lm_mesh_has_uvs(get()) != 0; }
  bool has_normals() const noexcept { return lm_mesh_has_normals(get()) != 0; }

  /// Packed xyz into `out` (>= 3 * vertex_count floats).
  Result<void> try_copy_positions(Span<float> out) const {
    return detail::make(lm_mesh_copy_positions(get(), out.data(), out.size()));
  }
  /// Triangle indices into `out` (>= 3 * triangle_count).
  Result<void> try_copy_triangles(Span<uint32_t> out) const {
    return detail::make(lm_mesh_copy_triangles(get(), out.data(), out.size()));
  }
  /// The library's unit area-weighted vertex normals, packed xyz.
  Result<void> try_copy_vertex_normals(Span<float> out) const {
    return detail::make(lm_mesh_copy_vertex_normals(get(), out.data(), out.size()));
  }
  Result<LmTopologyReport> try_topology() const {
    LmTopologyReport r = detail::report_init<LmTopologyReport>();
    const LmStatus s = lm_mesh_topology(get(), &r);
    return detail::make(s, std::move(r));
  }
  Result<void> try_save(const char* path) const { return detail::make(lm_mesh_save(get(), path)); }
  Result<void> try_save(const std::string& path) const { return try_save(path.c_str()); }
  /// lm_mesh_weld; `remap` may be empty (not wanted) or hold >= vertex_count entries.
  Result<Mesh> try_weld(double tolerance, Span<uint32_t> remap = {}, LmWeldReport* report = nullptr) const {
    LmMesh* m = nullptr;
    const LmStatus s = lm_mesh_weld(get(), tolerance, &m, remap.data(), remap.size(), report);
    return detail::make(s, Mesh(m));
  }

#if LM_HPP_EXCEPTIONS
  static Mesh create(const float* positions, std::size_t vertex_count, std::size_t stride_bytes,
                     Span<const uint32_t> triangle_indices) {
    return try_create(positions, vertex_count, stride_bytes, triangle_indices).value();
  }
  static Mesh create(Span<const float> xyz, Span<const uint32_t> triangle_indices) {
    return try_create(xyz, triangle_indices).value();
  }
  static Mesh load(const char* path) { return try_load(path).value(); }
  static Mesh load(const std::string& path) { return try_load(path).value(); }
  void copy_positions(Span<float> out) const { try_copy_positions(out).value(); }
  void copy_triangles(Span<uint32_t> out) const { try_copy_triangles(out).value(); }
  void copy_vertex_normals(Span<float> out) const { try_copy_vertex_normals(out).value(); }
  LmTopologyReport topology() const { return try_topology().value(); }
  void save(const char* path) const { try_save(path).value(); }
  void save(const std::string& path) const { try_save(path).value(); }
  Mesh weld(double tolerance, Span<uint32_t> remap = {}, LmWeldReport* report = nullptr) const {
    return try_weld(tolerance, remap, report).value();
  }
#endif
};

// ---------------------------------------------------------------------------------------------
// Metro
// ---------------------------------------------------------------------------------------------

/// lm_metro: Metro distance between `a` and `b` both ways.
template <class F = NoProgress>
Result<LmMetroReport> try_metro(const Mesh& a, const Mesh& b, const MetroOptions& options = MetroOptions(),
                                F&& progress = F()) {
  LmMetroReport r = detail::report_init<LmMetroReport>();
  const LmStatus s = detail::with_progress_options(
      static_cast<const LmMetroOptions&>(options), progress,
      [&](const LmMetroOptions* o) { return lm_metro(a.get(), b.get(), o, &r); });
  return detail::make(s, std::move(r));
}
#if LM_HPP_EXCEPTIONS
template <class F = NoProgress>
LmMetroReport metro(const Mesh& a, const Mesh& b, const MetroOptions& options = MetroOptions(), F&& progress = F()) {
  return try_metro(a, b, options, std::forward<F>(progress)).value();
}
#endif

// ---------------------------------------------------------------------------------------------
// Param
// ---------------------------------------------------------------------------------------------

/// Caller-allocated outputs of Param::copy / copy_f64: each span empty (skipped) or holding
/// >= point_count elements.
template <class Real>
struct ParamArrays {
  Span<uint32_t> triangle;
  Span<Real> alpha;
  Span<Real> beta;
  Span<Real> d;
  Span<uint8_t> status;
};

/// A normal-volume parameterisation (LmParam).
class Param : public detail::Handle<LmParam, &lm_param_destroy> {
 public:
  using Handle::Handle;

  /// lm_param_build: the vertices of `detail` over `control`'s normal-volumes.
  template <class F = NoProgress>
  static Result<Param> try_build(const Mesh& control, const Mesh& detail, const ParamOptions& options = ParamOptions(),
                                 LmParamReport* report = nullptr, F&& progress = F()) {
    LmParam* p = nullptr;
    const LmStatus s = detail::with_progress_options(
        static_cast<const LmParamOptions&>(options), progress,
        [&](const LmParamOptions* o) { return lm_param_build(control.get(), detail.get(), o, &p, report); });
    return detail::make(s, Param(p));
  }
  /// lm_param_build_points: `point_count` float3 records `stride_bytes` apart (0 = packed).
  template <class F = NoProgress>
  static Result<Param> try_build_points(const Mesh& control, const float* points, std::size_t point_count,
                                        std::size_t stride_bytes, const ParamOptions& options = ParamOptions(),
                                        LmParamReport* report = nullptr, F&& progress = F()) {
    LmParam* p = nullptr;
    const LmStatus s = detail::with_progress_options(
        static_cast<const LmParamOptions&>(options), progress, [&](const LmParamOptions* o) {
          return lm_param_build_points(control.get(), points, point_count, stride_bytes, o, &p, report);
        });
    return detail::make(s, Param(p));
  }
  static Result<Param> try_load(const char* path) {
    LmParam* p = nullptr;
    const LmStatus s = lm_param_load(path, &p);
    return detail::make(s, Param(p));
  }
  static Result<Param> try_load(const std::string& path) { return try_load(path.c_str()); }

  std::size_t point_count() const noexcept { return lm_param_point_count(get()); }

  /// lm_param_copy: (r, alpha, beta, d as float, status) into the non-empty spans. All
  /// non-empty spans must hold >= point_count elements (the smallest size is passed as the
  /// capacity).
  Result<void> try_copy(const ParamArrays<float>& out) const {
    return detail::make(lm_param_copy(get(), out.triangle.data(), out.alpha.data(), out.beta.data(), out.d.data(),
                                      out.status.data(), capacity(out)));
  }
  /// lm_param_copy_f64: the exact values.
  Result<void> try_copy_f64(const ParamArrays<double>& out) const {
    return detail::make(lm_param_copy_f64(get(), out.triangle.data(), out.alpha.data(), out.beta.data(),
                                          out.d.data(), out.status.data(), capacity(out)));
  }
  Result<LmParamReport> try_report() const {
    LmParamReport r = detail::report_init<LmParamReport>();
    const LmStatus s = lm_param_report(get(), &r);
    return detail::make(s, std::move(r));
  }
  /// The control mesh the parameterisation was built on (a new handle).
  Result<Mesh> try_control() const {
    LmMesh* m = nullptr;
    const LmStatus s = lm_param_control(get(), &m);
    return detail::make(s, Mesh(m));
  }
  /// lm_param_rebuild: eq 6 over `control_like` into packed xyz (>= 3 * point_count floats).
  Result<void> try_rebuild(const Mesh& control_like, Span<float> out_xyz) const {
    return detail::make(lm_param_rebuild(get(), control_like.get(), out_xyz.data(), out_xyz.size()));
  }
  template <class F = NoProgress>
  Result<LmParamCheckReport> try_check(const Mesh& detail_mesh, const ParamCheckOptions& options = ParamCheckOptions(),
                                       F&& progress = F()) const {
    LmParamCheckReport r = detail::report_init<LmParamCheckReport>();
    const LmStatus s = detail::with_progress_options(
        static_cast<const LmParamCheckOptions&>(options), progress,
        [&](const LmParamCheckOptions* o) { return lm_param_check(get(), detail_mesh.get(), o, &r); });
    return detail::make(s, std::move(r));
  }
  /// Per detail triangle LM_PARAM_* bits into `out_flags` (>= triangle count).
  template <class F = NoProgress>
  Result<void> try_check_triangles(const Mesh& detail_mesh, Span<uint8_t> out_flags,
                                   const ParamCheckOptions& options = ParamCheckOptions(), F&& progress = F()) const {
    const LmStatus s = detail::with_progress_options(
        static_cast<const LmParamCheckOptions&>(options), progress, [&](const LmParamCheckOptions* o) {
          return lm_param_check_triangles(get(), detail_mesh.get(), o, out_flags.data(), out_flags.size());
        });
    return detail::make(s);
  }
  Result<void> try_save(const char* path) const { return detail::make(lm_param_save(get(), path)); }
  Result<void> try_save(const std::string& path) const { return try_save(path.c_str()); }

#if LM_HPP_EXCEPTIONS
  template <class F = NoProgress>
  static Param build(const Mesh& control, const Mesh& detail, const ParamOptions& options = ParamOptions(),
                     LmParamReport* report = nullptr, F&& progress = F()) {
    return try_build(control, detail, options, report, std::forward<F>(progress)).value();
  }
  template <class F = NoProgress>
  static Param build_points(const Mesh& control, const float* points, std::size_t point_count, std::size_t stride_bytes,
                            const ParamOptions& options = ParamOptions(), LmParamReport* report = nullptr,
                            F&& progress = F()) {
    return try_build_points(control, points, point_count, stride_bytes, options, report, std::forward<F>(progress))
        .value();
  }
  static Param load(const char* path) { return try_load(path).value(); }
  static Param load(const std::string& path) { return try_load(path).value(); }
  void copy(const ParamArrays<float>& out) const { try_copy(out).value(); }
  void copy_f64(const ParamArrays<double>& out) const { try_copy_f64(out).value(); }
  LmParamReport report() const { return try_report().value(); }
  Mesh control() const { return try_control().value(); }
  void rebuild(const Mesh& control_like, Span<float> out_xyz) const { try_rebuild(control_like, out_xyz).value(); }
  template <class F = NoProgress>
  LmParamCheckReport check(const Mesh& detail_mesh, const ParamCheckOptions& options = ParamCheckOptions(),
                           F&& progress = F()) const {
    return try_check(detail_mesh, options, std::forward<F>(progress)).value();
  }
  template <class F = NoProgress>
  void check_triangles(const Mesh& detail_mesh, Span<uint8_t> out_flags,
                       const ParamCheckOptions& options = ParamCheckOptions(), F&& progress = F()) const {
    try_check_triangles(detail_mesh, out_flags, options, std::forward<F>(progress)).value();
  }
  void save(const char* path) const { try_save(path).value(); }
  void save(const std::string& path) const { try_save(path).value(); }
#endif

 private:
  template <class Real>
  static std::size_t capacity(const ParamArrays<Real>& out) noexcept {
    std::size_t c = SIZE_MAX;
    bool any = false;
    auto take = [&](const auto& span) {
      if (span.data() != nullptr) {
        any = true;
        if (span.size() < c) c = span.size();
      }
    };
    take(out.triangle);
    take(out.alpha);
    take(out.beta);
    take(out.d);
    take(out.status);
    return any ? c : 0;
  }
};

// ---------------------------------------------------------------------------------------------
// Injective simplification
// ---------------------------------------------------------------------------------------------

/// What lm_simplify_injective returns: the control mesh, the parameterisation of the input's
/// vertices over it (empty when not requested) and the report.
struct Simplified {
  Mesh control;
  Param param;
  LmSimplifyReport report{};
};

/// lm_simplify_injective; `with_param` false passes NULL for the parameterisation.
template <class F = NoProgress>
Result<Simplified> try_simplify_injective(const Mesh& mesh, const SimplifyOptions& options, F&& progress = F(),
                                          bool with_param = true) {
  Simplified out;
  out.report = detail::report_init<LmSimplifyReport>();
  LmMesh* control = nullptr;
  LmParam* param = nullptr;
  const LmStatus s = detail::with_progress(progress, [&](LmProgressFn fn, void* user) {
    return lm_simplify_injective(mesh.get(), &options, fn, user, &control, with_param ? &param : nullptr,
                                 &out.report);
  });
  out.control.reset(control);
  out.param.reset(param);
  return detail::make(s, std::move(out));
}
#if LM_HPP_EXCEPTIONS
template <class F = NoProgress>
Simplified simplify_injective(const Mesh& mesh, const SimplifyOptions& options, F&& progress = F(),
                              bool with_param = true) {
  return try_simplify_injective(mesh, options, std::forward<F>(progress), with_param).value();
}
#endif

// ---------------------------------------------------------------------------------------------
// Fitting
// ---------------------------------------------------------------------------------------------

/// What lm_fit / lm_fit_mesh return. LM_STATUS_NOT_CONVERGED is not a failure of the outputs
/// (the C function writes them): the Result is then ok and `converged` is false.
struct Fitted {
  Mesh mesh;
  LmFitReport report{};
  bool converged = false;
};

namespace detail {
inline Result<Fitted> fitted(LmStatus s, LmMesh* m, const LmFitReport& r) {
  if (s == LM_STATUS_NOT_CONVERGED) {
    Fitted f{Mesh(m), r, false};
    return Result<Fitted>(std::move(f));
  }
  Fitted f{Mesh(m), r, true};
  return make(s, std::move(f));
}
}  // namespace detail

/// lm_fit_mesh: fits `template_mesh` to the data mesh.
template <class F = NoProgress>
Result<Fitted> try_fit_mesh(const Mesh& template_mesh, const Mesh& data, const FitOptions& options = FitOptions(),
                            F&& progress = F()) {
  LmMesh* m = nullptr;
  LmFitReport r = detail::report_init<LmFitReport>();
  const LmStatus s = detail::with_progress(progress, [&](LmProgressFn fn, void* user) {
    return lm_fit_mesh(template_mesh.get(), data.get(), &options, fn, user, &m, &r);
  });
  return detail::fitted(s, m, r);
}
/// lm_fit: fits `template_mesh` to `point_count` float3 records `stride_bytes` apart.
template <class F = NoProgress>
Result<Fitted> try_fit(const Mesh& template_mesh, const float* points, std::size_t point_count, std::size_t stride_bytes,
                       const FitOptions& options = FitOptions(), F&& progress = F()) {
  LmMesh* m = nullptr;
  LmFitReport r = detail::report_init<LmFitReport>();
  const LmStatus s = detail::with_progress(progress, [&](LmProgressFn fn, void* user) {
    return lm_fit(template_mesh.get(), points, point_count, stride_bytes, &options, fn, user, &m, &r);
  });
  return detail::fitted(s, m, r);
}
#if LM_HPP_EXCEPTIONS
template <class F = NoProgress>
Fitted fit_mesh(const Mesh& template_mesh, const Mesh& data, const FitOptions& options = FitOptions(), F&& progress = F()) {
  return try_fit_mesh(template_mesh, data, options, std::forward<F>(progress)).value();
}
template <class F = NoProgress>
Fitted fit(const Mesh& template_mesh, const float* points, std::size_t point_count, std::size_t stride_bytes,
           const FitOptions& options = FitOptions(), F&& progress = F()) {
  return try_fit(template_mesh, points, point_count, stride_bytes, options, std::forward<F>(progress)).value();
}
#endif

// ---------------------------------------------------------------------------------------------
// Atlas
// ---------------------------------------------------------------------------------------------

/// A texture atlas of a control mesh (LmAtlas). The displacement functions (bake, rebuild,
/// image I/O) take it through get().
class Atlas : public detail::Handle<LmAtlas, &lm_atlas_destroy> {
 public:
  using Handle::Handle;
  static Result<Atlas> try_generate(const Mesh& control, const AtlasOptions& options = AtlasOptions(),
                                    LmAtlasReport* report = nullptr) {
    LmAtlas* a = nullptr;
    const LmStatus s = lm_atlas_generate(control.get(), &options, &a, report);
    return detail::make(s, Atlas(a));
  }
  static Result<Atlas> try_from_mesh_uvs(const Mesh& control) {
    LmAtlas* a = nullptr;
    const LmStatus s = lm_atlas_from_mesh_uvs(control.get(), &a);
    return detail::make(s, Atlas(a));
  }
  std::size_t triangle_count() const noexcept { return lm_atlas_triangle_count(get()); }
  uint32_t chart_count() const noexcept { return lm_atlas_chart_count(get()); }
  /// Three UVs per triangle into `out` (>= 6 * triangle_count floats).
  Result<void> try_copy_uvs(Span<float> out) const {
    return detail::make(lm_atlas_copy_uvs(get(), out.data(), out.size()));
  }
  Result<void> try_copy_charts(Span<uint32_t> out) const {
    return detail::make(lm_atlas_copy_charts(get(), out.data(), out.size()));
  }
#if LM_HPP_EXCEPTIONS
  static Atlas generate(const Mesh& control, const AtlasOptions& options = AtlasOptions(),
                        LmAtlasReport* report = nullptr) {
    return try_generate(control, options, report).value();
  }
  static Atlas from_mesh_uvs(const Mesh& control) { return try_from_mesh_uvs(control).value(); }
  void copy_uvs(Span<float> out) const { try_copy_uvs(out).value(); }
  void copy_charts(Span<uint32_t> out) const { try_copy_charts(out).value(); }
#endif
};

// ---------------------------------------------------------------------------------------------
// Skeleton, motion, skin, detail
// ---------------------------------------------------------------------------------------------

/// A skeleton (LmSkeleton).
class Skeleton : public detail::Handle<LmSkeleton, &lm_skeleton_destroy> {
 public:
  using Handle::Handle;
  /// lm_skeleton_create: per joint a parent (-1 root), a name (or an empty `names` span),
  /// 4 rotation doubles (x, y, z, w) and 3 translation doubles.
  static Result<Skeleton> try_create(Span<const int32_t> parents, Span<const char* const> names,
                                     Span<const double> bind_rotations, Span<const double> bind_translations) {
    const std::size_t n = parents.size();
    if ((!names.empty() && names.size() != n) || bind_rotations.size() != 4 * n ||
        bind_translations.size() != 3 * n) {
      // The C function cannot see the spans' sizes: check them here rather than read past them.
      return Result<Skeleton>::failure(LM_STATUS_INVALID_ARGUMENT,
                                       "lm::Skeleton::create: names, bind_rotations and bind_translations must hold "
                                       "1, 4 and 3 entries per parent");
    }
    LmSkeleton* k = nullptr;
    const LmStatus s = lm_skeleton_create(n, parents.data(), names.empty() ? nullptr : names.data(),
                                          bind_rotations.data(), bind_translations.data(), &k);
    return detail::make(s, Skeleton(k));
  }
  static Result<Skeleton> try_load(const char* path) {
    LmSkeleton* k = nullptr;
    const LmStatus s = lm_skeleton_load(path, &k);
    return detail::make(s, Skeleton(k));
  }
  static Result<Skeleton> try_load(const std::string& path) { return try_load(path.c_str()); }
  std::size_t joint_count() const { return lm_skeleton_joint_count(get()); }
  /// -1 for a root, -2 for an index out of range.
  int32_t joint_parent(std::size_t joint) const noexcept { return lm_skeleton_joint_parent(get(), joint); }
  /// Owned by the skeleton; nullptr out of range.
  const char* joint_name(std::size_t joint) const noexcept { return lm_skeleton_joint_name(get(), joint); }
  /// Forward kinematics (`rotations`/`translations` empty: the bind pose) into joint_count
  /// records of 4 and 3 doubles.
  Result<void> try_world(Span<const double> rotations, Span<const double> translations, Span<double> out_rotations,
                         Span<double> out_translations) const {
    const std::size_t n = joint_count();
    if (out_rotations.size() < 4 * n || out_translations.size() < 3 * n || (!rotations.empty() && rotations.size() < 4 * n) ||
        (!translations.empty() && translations.size() < 3 * n)) {
      return Result<void>::failure(LM_STATUS_BUFFER_TOO_SMALL,
                                   "lm::Skeleton::world: rotations need 4 and translations 3 doubles per joint");
    }
    return detail::make(lm_skeleton_world(get(), rotations.empty() ? nullptr : rotations.data(),
                                          translations.empty() ? nullptr : translations.data(), out_rotations.data(),
                                          out_translations.data()));
  }
#if LM_HPP_EXCEPTIONS
  static Skeleton create(Span<const int32_t> parents, Span<const char* const> names, Span<const double> bind_rotations,
                         Span<const double> bind_translations) {
    return try_create(parents, names, bind_rotations, bind_translations).value();
  }
  static Skeleton load(const char* path) { return try_load(path).value(); }
  static Skeleton load(const std::string& path) { return try_load(path).value(); }
  void world(Span<const double> rotations, Span<const double> translations, Span<double> out_rotations,
             Span<double> out_translations) const {
    try_world(rotations, translations, out_rotations, out_translations).value();
  }
#endif
};

/// A motion clip (LmMotion).
class Motion : public detail::Handle<LmMotion, &lm_motion_destroy> {
 public:
  using Handle::Handle;
  static Result<Motion> try_load(const char* path, std::size_t clip_index = 0) {
    LmMotion* m = nullptr;
    const LmStatus s = lm_motion_load(path, clip_index, &m);
    return detail::make(s, Motion(m));
  }
  static Result<Motion> try_load(const std::string& path, std::size_t clip_index = 0) {
    return try_load(path.c_str(), clip_index);
  }
  std::size_t frame_count() const noexcept { return lm_motion_frame_count(get()); }
  double frame_time() const noexcept { return lm_motion_frame_time(get()); }
  Result<Skeleton> try_skeleton() const {
    LmSkeleton* k = nullptr;
    const LmStatus s = lm_motion_skeleton(get(), &k);
    return detail::make(s, Skeleton(k));
  }
  /// Frame `frame`'s local rotations (4 per joint) and translations (3 per joint) of the clip's
  /// skeleton. The C function takes no capacity: the spans must hold 4 and 3 doubles per joint
  /// (skeleton().joint_count()).
  Result<void> try_pose(std::size_t frame, Span<double> out_rotations, Span<double> out_translations) const {
    return detail::make(lm_motion_pose(get(), frame, out_rotations.data(), out_translations.data()));
  }
  /// lm_motion_retarget (empty name spans: guess the map).
  Result<Motion> try_retarget(const Skeleton& target, Span<const char* const> source_names = {},
                              Span<const char* const> target_names = {}, double scale = 0.0) const {
    LmMotion* m = nullptr;
    const LmStatus s =
        lm_motion_retarget(get(), target.get(), source_names.empty() ? nullptr : source_names.data(),
                           target_names.empty() ? nullptr : target_names.data(), source_names.size(), scale, &m);
    return detail::make(s, Motion(m));
  }
#if LM_HPP_EXCEPTIONS
  static Motion load(const char* path, std::size_t clip_index = 0) { return try_load(path, clip_index).value(); }
  static Motion load(const std::string& path, std::size_t clip_index = 0) { return try_load(path, clip_index).value(); }
  Skeleton skeleton() const { return try_skeleton().value(); }
  void pose(std::size_t frame, Span<double> out_rotations, Span<double> out_translations) const {
    try_pose(frame, out_rotations, out_translations).value();
  }
  Motion retarget(const Skeleton& target, Span<const char* const> source_names = {},
                  Span<const char* const> target_names = {}, double scale = 0.0) const {
    return try_retarget(target, source_names, target_names, scale).value();
  }
#endif
};

/// A skin (LmSkin): skeleton, bind-pose control mesh and weights.
class Skin : public detail::Handle<LmSkin, &lm_skin_destroy> {
 public:
  using Handle::Handle;
  /// lm_skin_create: 4 joints and 4 weights per control vertex.
  static Result<Skin> try_create(const Skeleton& skeleton, const Mesh& control, Span<const uint32_t> joints,
                                 Span<const float> weights, LmWeightRepairs* report = nullptr) {
    LmSkin* k = nullptr;
    if (joints.size() != 4 * control.vertex_count() || weights.size() != 4 * control.vertex_count()) {
      return Result<Skin>::failure(LM_STATUS_INVALID_ARGUMENT,
                                   "lm::Skin::create: joints and weights must hold 4 entries per control vertex");
    }
    const LmStatus s = lm_skin_create(skeleton.get(), control.get(), joints.data(), weights.data(), &k, report);
    return detail::make(s, Skin(k));
  }
  static Result<Skin> try_create_automatic(const Skeleton& skeleton, const Mesh& control) {
    LmSkin* k = nullptr;
    const LmStatus s = lm_skin_create_automatic(skeleton.get(), control.get(), &k);
    return detail::make(s, Skin(k));
  }
  static Result<Skin> try_load(const char* path, bool weld = true, LmWeightRepairs* report = nullptr) {
    LmSkin* k = nullptr;
    const LmStatus s = lm_skin_load(path, weld ? 1 : 0, &k, report);
    return detail::make(s, Skin(k));
  }
  std::size_t vertex_count() const noexcept { return lm_skin_vertex_count(get()); }
  Result<Skeleton> try_skeleton() const {
    LmSkeleton* k = nullptr;
    const LmStatus s = lm_skin_parts(get(), &k, nullptr);
    return detail::make(s, Skeleton(k));
  }
  Result<Mesh> try_control() const {
    LmMesh* m = nullptr;
    const LmStatus s = lm_skin_parts(get(), nullptr, &m);
    return detail::make(s, Mesh(m));
  }
  Result<void> try_copy_weights(Span<uint32_t> out_joints, Span<float> out_weights) const {
    const std::size_t cap = out_joints.size() < out_weights.size() ? out_joints.size() : out_weights.size();
    return detail::make(lm_skin_copy_weights(get(), out_joints.data(), out_weights.data(), cap / 4));
  }
  /// Skins the control mesh into a pose (rotations 4 and translations 3 doubles per joint).
  Result<void> try_pose(const double* rotations, const double* translations, uint32_t method,
                        Span<float> out_xyz) const {
    return detail::make(lm_skin_pose(get(), rotations, translations, method, out_xyz.data(), out_xyz.size()));
  }
#if LM_HPP_EXCEPTIONS
  static Skin create(const Skeleton& skeleton, const Mesh& control, Span<const uint32_t> joints, Span<const float> weights,
                     LmWeightRepairs* report = nullptr) {
    return try_create(skeleton, control, joints, weights, report).value();
  }
  static Skin create_automatic(const Skeleton& skeleton, const Mesh& control) {
    return try_create_automatic(skeleton, control).value();
  }
  static Skin load(const char* path, bool weld = true, LmWeightRepairs* report = nullptr) {
    return try_load(path, weld, report).value();
  }
  Skeleton skeleton() const { return try_skeleton().value(); }
  Mesh control() const { return try_control().value(); }
  void copy_weights(Span<uint32_t> out_joints, Span<float> out_weights) const {
    try_copy_weights(out_joints, out_weights).value();
  }
  void pose(const double* rotations, const double* translations, uint32_t method, Span<float> out_xyz) const {
    try_pose(rotations, translations, method, out_xyz).value();
  }
#endif
};

/// The detail layer over a control mesh (LmDetail).
class Detail : public detail::Handle<LmDetail, &lm_detail_destroy> {
 public:
  using Handle::Handle;
  static Result<Detail> try_from_param(const Param& param, const Mesh& detail_mesh) {
    LmDetail* d = nullptr;
    const LmStatus s = lm_detail_from_param(param.get(), detail_mesh.get(), &d);
    return detail::make(s, Detail(d));
  }
  std::size_t vertex_count() const noexcept { return lm_detail_vertex_count(get()); }
  std::size_t triangle_count() const noexcept { return lm_detail_triangle_count(get()); }
  Result<void> try_copy_triangles(Span<uint32_t> out) const {
    return detail::make(lm_detail_copy_triangles(get(), out.data(), out.size()));
  }
  /// lm_animate_frame: skins `skin`'s control into the pose and rebuilds this detail on it.
  Result<void> try_animate_frame(const Skin& skin, const double* rotations, const double* translations,
                                 uint32_t method, Span<float> out_xyz) const {
    return detail::make(
        lm_animate_frame(skin.get(), get(), rotations, translations, method, out_xyz.data(), out_xyz.size()));
  }
#if LM_HPP_EXCEPTIONS
  static Detail from_param(const Param& param, const Mesh& detail_mesh) {
    return try_from_param(param, detail_mesh).value();
  }
  void copy_triangles(Span<uint32_t> out) const { try_copy_triangles(out).value(); }
  void animate_frame(const Skin& skin, const double* rotations, const double* translations, uint32_t method,
                     Span<float> out_xyz) const {
    try_animate_frame(skin, rotations, translations, method, out_xyz).value();
  }
#endif
};

// ---------------------------------------------------------------------------------------------
// Versions
// ---------------------------------------------------------------------------------------------

/// "layermesh X.Y.Z" of the loaded library.
inline const char* version() noexcept { return lm_version(); }
/// True when the loaded library's ABI is the one this header was compiled against.
inline bool abi_compatible() noexcept { return lm_abi_version() == LM_ABI_VERSION; }

// The handles are pointer-sized, move-only and nothrow-movable.
static_assert(sizeof(Mesh) == sizeof(LmMesh*), "Mesh is one pointer");
static_assert(!std::is_copy_constructible_v<Mesh> && !std::is_copy_assignable_v<Mesh>, "Mesh is move-only");
static_assert(std::is_nothrow_move_constructible_v<Mesh> && std::is_nothrow_move_assignable_v<Mesh>,
              "Mesh moves without throwing");

}  // namespace lm

#endif  // LAYERMESH_HPP
