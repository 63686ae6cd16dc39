// The verification of uvms_gym/optim/verify.py (_check) in C++ on Pinocchio's C++ library.
//
// The same Pinocchio models the Python side builds (serialized with Model.saveToString), the
// same algorithms (computeFrameJacobian, updateFramePlacement, computeGeneralizedGravity on the
// model and on its reversed-gravity buoyancy twin) and the same checks, in the same order, so a
// tracked step's verification costs a few microseconds instead of ~40 us of Python around the
// Pinocchio calls. verify.py tests it against the Python checks; NaNs propagate as there.
//
// Built on demand by `uvms-gym build` (uvms_gym/optim/fastverify.py), never on import.

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/model.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/math.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/serialization.hpp>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

namespace {

using Vec = Eigen::VectorXd;
using Mat3 = Eigen::Matrix3d;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// max() that is NaN when either side is, like the Python checks (_nanmax, _excess).
inline double mx(double a, double b) { return (std::isnan(a) || std::isnan(b)) ? kNaN : (a > b ? a : b); }

// max(0, lo - v, v - hi) over entries.
double excess(const double* v, const double* lo, const double* hi, int n) {
  double w = 0.0;
  for (int i = 0; i < n; ++i) w = mx(w, mx(lo[i] - v[i], v[i] - hi[i]));
  return w;
}

// |so3_log(R)| = atan2(|vee(R)|, (trace R - 1) / 2), exact on [0, pi] (geometry.rotation_angle).
double rotation_angle(const Mat3& R) {
  double w0 = (R(2, 1) - R(1, 2)) / 2, w1 = (R(0, 2) - R(2, 0)) / 2, w2 = (R(1, 0) - R(0, 1)) / 2;
  return std::atan2(std::sqrt(w0 * w0 + w1 * w1 + w2 * w2), (R(0, 0) + R(1, 1) + R(2, 2) - 1.0) / 2.0);
}

struct Verifier {
  pinocchio::Model model, buoyancy;
  pinocchio::Data data, buoyancy_data;
  pinocchio::FrameIndex ee;
  std::vector<pinocchio::FrameIndex> frames;
  int n, p, m;  // joints, thrusters, arm points
  // limits, as verify._Limits holds them
  std::vector<double> q_lo, q_hi, t_lo, t_hi, u_lo, u_hi, w_lo, w_hi, att_lo, att_hi, hull_lo, hull_hi;
  std::vector<double> tcm;         // 6 x p, row-major
  std::vector<double> arm_points;  // m x n, row-major
  Eigen::Matrix<double, 6, Eigen::Dynamic> J;
};

void copy(std::vector<double>& dst, const double* src, int k) { dst.assign(src, src + k); }

}  // namespace

extern "C" {

// Limits layout (doubles): q_lo, q_hi, torque_lo, torque_hi (n each), u_lo, u_hi (p each),
// wrench_lo, wrench_hi (6 each), attitude_lo, attitude_hi (2 each), hull_min, hull_max (3 each),
// tcm (6 p, row-major), arm_points (m n, row-major).
void* uvms_verifier_new(const char* model, long model_len, const char* buoyancy, long buoyancy_len, long ee,
                        const long* frames, int n, int p, int m, const double* limits) {
  try {
    auto* v = new Verifier();
    v->model.loadFromString(std::string(model, model_len));
    v->buoyancy.loadFromString(std::string(buoyancy, buoyancy_len));
    v->data = pinocchio::Data(v->model);
    v->buoyancy_data = pinocchio::Data(v->buoyancy);
    v->ee = static_cast<pinocchio::FrameIndex>(ee);
    v->frames.assign(frames, frames + n);
    v->n = n, v->p = p, v->m = m;
    const double* x = limits;
    copy(v->q_lo, x, n), x += n;
    copy(v->q_hi, x, n), x += n;
    copy(v->t_lo, x, n), x += n;
    copy(v->t_hi, x, n), x += n;
    copy(v->u_lo, x, p), x += p;
    copy(v->u_hi, x, p), x += p;
    copy(v->w_lo, x, 6), x += 6;
    copy(v->w_hi, x, 6), x += 6;
    copy(v->att_lo, x, 2), x += 2;
    copy(v->att_hi, x, 2), x += 2;
    copy(v->hull_lo, x, 3), x += 3;
    copy(v->hull_hi, x, 3), x += 3;
    copy(v->tcm, x, 6 * p), x += 6 * p;
    copy(v->arm_points, x, m * n);
    v->J.setZero(6, v->model.nv);
    if (v->model.nq != 7 + n || v->model.nv != 6 + n) {
      delete v;
      return nullptr;
    }
    return v;
  } catch (...) {
    return nullptr;
  }
}

void uvms_verifier_free(void* handle) { delete static_cast<Verifier*>(handle); }

// in: eta (6), q (n), lam (2), pose (6), u (p), a_f (3), a_mu (3), scene (4: panel limit x,
// seabed limit z, arm-hull clearance, panel plane x); flags: bit 0 scene, bit 1 allocation,
// bit 2 fix_roll_pitch.
// out (14 + 6 + n): position, orientation, attitude, joint_limits, lam_sign, panel, seabed,
// arm_hull, joint_torque, allocation, thrust_limits, wrench_box, position_error, arm_panel, tau.
int uvms_verify(void* handle, const double* in, long flags, double* out) {
  auto& v = *static_cast<Verifier*>(handle);
  const int n = v.n, p = v.p;
  const double *eta = in, *q = in + 6, *lam = in + 6 + n, *pose = lam + 2, *u = pose + 6;
  const double *a_f = u + p, *a_mu = a_f + 3, *sc = a_mu + 3;
  const bool scene = flags & 1, allocation = flags & 2, fix_roll_pitch = flags & 4;

  // Pinocchio configuration [x y z, quaternion (x y z w) of Rz Ry Rx, q] (geometry.rpy_to_quaternion).
  Vec qpin(7 + n);
  double cr = std::cos(0.5 * eta[3]), sr = std::sin(0.5 * eta[3]);
  double cp = std::cos(0.5 * eta[4]), sp = std::sin(0.5 * eta[4]);
  double cy = std::cos(0.5 * eta[5]), sy = std::sin(0.5 * eta[5]);
  qpin << eta[0], eta[1], eta[2], sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
      cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy, Eigen::Map<const Vec>(q, n);

  v.J.setZero();
  pinocchio::computeFrameJacobian(v.model, v.data, qpin, v.ee, pinocchio::LOCAL_WORLD_ALIGNED, v.J);
  const pinocchio::SE3& oMe = pinocchio::updateFramePlacement(v.model, v.data, v.ee);
  Vec g = pinocchio::computeGeneralizedGravity(v.model, v.data, qpin);
  g += pinocchio::computeGeneralizedGravity(v.buoyancy, v.buoyancy_data, qpin);

  const Eigen::Vector3d& pE = oMe.translation();
  const Mat3& R_E = oMe.rotation();
  double dx = pE[0] - pose[0], dy = pE[1] - pose[1], dz = pE[2] - pose[2];
  out[0] = mx(mx(std::fabs(dx), std::fabs(dy)), std::fabs(dz));
  Mat3 R_d = pinocchio::rpy::rpyToMatrix(pose[3], pose[4], pose[5]);
  out[1] = rotation_angle(R_d.transpose() * R_E);
  out[2] = fix_roll_pitch ? mx(std::fabs(eta[3]), std::fabs(eta[4])) : excess(eta + 3, v.att_lo.data(), v.att_hi.data(), 2);
  out[3] = excess(q, v.q_lo.data(), v.q_hi.data(), n);
  out[4] = mx(0.0, mx(-lam[0], -lam[1]));

  out[5] = out[6] = out[7] = out[13] = 0.0;
  if (scene) {
    Mat3 R_V = pinocchio::rpy::rpyToMatrix(eta[3], eta[4], eta[5]);
    double top_x = 0.0, top_z = 0.0;
    for (int k = 0; k < 3; ++k) {
      top_x += mx(R_V(0, k) * v.hull_lo[k], R_V(0, k) * v.hull_hi[k]);
      top_z += mx(R_V(2, k) * v.hull_lo[k], R_V(2, k) * v.hull_hi[k]);
    }
    out[5] = mx(0.0, eta[0] + top_x - sc[0]);
    out[6] = mx(0.0, eta[2] + top_z - sc[1]);
    std::vector<Eigen::Vector3d> origins(n);
    for (int i = 0; i < n; ++i) origins[i] = pinocchio::updateFramePlacement(v.model, v.data, v.frames[i]).translation();
    double closest2 = std::numeric_limits<double>::infinity(), front = pE[0];
    for (int r = 0; r < v.m; ++r) {
      Eigen::Vector3d pt = Eigen::Vector3d::Zero();
      for (int i = 0; i < n; ++i) pt += v.arm_points[r * n + i] * origins[i];
      front = mx(front, pt[0]);
      Eigen::Vector3d local = R_V.transpose() * (pt - Eigen::Vector3d(eta[0], eta[1], eta[2]));
      double d2 = 0.0;
      for (int k = 0; k < 3; ++k) {
        double gap = local[k] - std::fmin(std::fmax(local[k], v.hull_lo[k]), v.hull_hi[k]);
        d2 += gap * gap;
      }
      closest2 = std::isnan(d2) ? kNaN : (d2 < closest2 ? d2 : closest2);
    }
    out[7] = mx(0.0, sc[2] - std::sqrt(closest2));
    // The arm and the EE stay on the UVMS side of the panel plane (the EE may touch the handle).
    out[13] = mx(0.0, front - sc[3]);
  }

  // tau = g + J^T h_e, h_e = [lam_f R_E a_f; lam_mu R_E a_mu] with unit axes (verify._unit).
  auto unit = [](const double* a, double scale) {
    double norm = std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]), s = scale / norm;
    return Eigen::Vector3d(a[0] * s, a[1] * s, a[2] * s);
  };
  Eigen::Matrix<double, 6, 1> h;
  h << R_E * unit(a_f, lam[0]), R_E * unit(a_mu, lam[1]);
  Vec tau = g + v.J.transpose() * h;
  double* tau_out = out + 14;
  for (int i = 0; i < 6 + n; ++i) tau_out[i] = tau[i];
  out[8] = excess(tau_out + 6, v.t_lo.data(), v.t_hi.data(), n);
  out[9] = out[10] = out[11] = 0.0;
  if (allocation) {
    double worst = 0.0;
    for (int r = 0; r < 6; ++r) {
      double s = 0.0;
      for (int k = 0; k < p; ++k) s += v.tcm[r * p + k] * u[k];
      worst = mx(worst, std::fabs(s - tau_out[r]));
    }
    out[9] = worst;
    out[10] = excess(u, v.u_lo.data(), v.u_hi.data(), p);
  } else {
    out[11] = excess(tau_out, v.w_lo.data(), v.w_hi.data(), 6);
  }
  out[12] = std::sqrt(dx * dx + dy * dy + dz * dz);
  return 0;
}

}  // extern "C"
