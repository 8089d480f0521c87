// elteam's native dynamics: Pinocchio's own C++ aba, crba and nonLinearEffects behind a
// C interface.
//
// A handle holds one or more Pinocchio models ("chunks", each with its Data), loaded
// from the strings pinocchio.Model.saveToString() gives in Python. Chunk k covers the
// next model.nv entries of the flat q, v, tau vectors, in the order the chunks were
// added. Every function catches C++ exceptions: none crosses the C interface.
//
// The plant's models run aba; a model-based law's nominal models (a handle of their
// own) run elteam_nominal.
//
// Built on first use by toolkit/plant/native/build.py (see that module for the flags).

#include <pinocchio/multibody.hpp>
#include <pinocchio/serialization.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <exception>
#include <string>
#include <vector>

namespace
{
  using Vector = Eigen::VectorXd;
  using ConstRef = Eigen::Ref<const Vector>;

  struct Chunk
  {
    pinocchio::Model model;
    pinocchio::Data data;
    long start;
  };

  struct Team
  {
    std::vector<Chunk *> chunks;
    long nv = 0;
    ~Team()
    {
      for (Chunk * c : chunks)
        delete c;
    }
  };
} // namespace

extern "C" {

// Version of this interface; build.py checks it after loading the library.
int elteam_shim_version()
{
  return 2;
}

// A new, empty handle (no chunk), or null.
void * elteam_new()
{
  try
  {
    return new Team();
  }
  catch (...)
  {
    return nullptr;
  }
}

// Append a model (its saveToString() text, `len` bytes) as the next chunk.
// Returns the handle's new total nv, or -1 when the text is not a model.
long elteam_add(void * handle, const char * text, long len)
{
  try
  {
    Team * team = static_cast<Team *>(handle);
    Chunk * c = new Chunk();
    try
    {
      c->model.loadFromString(std::string(text, static_cast<size_t>(len)));
      c->data = pinocchio::Data(c->model);
    }
    catch (...)
    {
      delete c;
      return -1;
    }
    c->start = team->nv;
    team->chunks.push_back(c);
    team->nv += c->model.nv;
    return team->nv;
  }
  catch (...)
  {
    return -1;
  }
}

void elteam_free(void * handle)
{
  delete static_cast<Team *>(handle);
}

// Total nv of the handle's chunks.
long elteam_nv(void * handle)
{
  return static_cast<Team *>(handle)->nv;
}

// q'' = aba(q, v, tau) chunk by chunk, into out. All arrays hold the handle's nv
// doubles. Returns 0, or 1 if Pinocchio threw.
int elteam_aba(void * handle, const double * q, const double * v, const double * tau, double * out)
{
  try
  {
    Team * team = static_cast<Team *>(handle);
    for (Chunk * c : team->chunks)
    {
      const long n = c->model.nv, s = c->start;
      const Eigen::Map<const Vector> qm(q + s, n), vm(v + s, n), tm(tau + s, n);
      const ConstRef qr(qm), vr(vm), tr(tm);
      const Vector & a = pinocchio::aba(c->model, c->data, qr, vr, tr, pinocchio::Convention::LOCAL);
      Eigen::Map<Vector>(out + s, n) = a;
    }
    return 0;
  }
  catch (...)
  {
    return 1;
  }
}

// The nominal terms chunk by chunk: M(q) (crba, its upper triangle) and
// h(q, v) = C(q, v) v + g(q) (nonLinearEffects). Chunk k's M goes to m as a row-major
// nv_k x nv_k block after those of the chunks before it (its lower triangle is left
// as it was); h holds the handle's nv doubles, as q and v do. Returns 0, or 1 if
// Pinocchio threw.
int elteam_nominal(void * handle, const double * q, const double * v, double * m, double * h)
{
  try
  {
    Team * team = static_cast<Team *>(handle);
    long base = 0;
    for (Chunk * c : team->chunks)
    {
      const long n = c->model.nv, s = c->start;
      const Eigen::Map<const Vector> qm(q + s, n), vm(v + s, n);
      const ConstRef qr(qm), vr(vm);
      const Eigen::MatrixXd & M = pinocchio::crba(c->model, c->data, qr, pinocchio::Convention::LOCAL);
      for (long r = 0; r < n; ++r)
        for (long k = r; k < n; ++k)
          m[base + r * n + k] = M(r, k);
      Eigen::Map<Vector>(h + s, n) = pinocchio::nonLinearEffects(c->model, c->data, qr, vr);
      base += n * n;
    }
    return 0;
  }
  catch (...)
  {
    return 1;
  }
}

} // extern "C"
