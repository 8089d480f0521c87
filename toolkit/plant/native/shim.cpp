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
// A handle split in two (elteam_split) runs aba on two threads: the caller takes the
// chunks before the split, the process's one helper thread the others. The helper
// spins between calls (a stage comes every few microseconds) and sleeps once none
// has come for SPIN; a forked child starts its own. Each chunk has its own Data, and
// each half writes its own part of out, so the result is the same bits either way.
//
// Built on first use by toolkit/plant/native/build.py (see that module for the flags).

#include <pinocchio/multibody.hpp>
#include <pinocchio/serialization.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <exception>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <pthread.h>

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
    size_t split = 0; // 0: one thread; else the helper takes chunks split..end
    ~Team()
    {
      for (Chunk * c : chunks)
        delete c;
    }
  };

  // aba on chunks [first, last); 0, or 1 if Pinocchio threw.
  int aba_range(Team * team, size_t first, size_t last, const double * q, const double * v,
                const double * tau, double * out)
  {
    try
    {
      for (size_t k = first; k < last; ++k)
      {
        Chunk * c = team->chunks[k];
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

  inline void relax()
  {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#else
    std::this_thread::yield();
#endif
  }

  const auto SPIN = std::chrono::milliseconds(2);

  // The process's helper thread and the one job it is given at a time. What each side
  // writes has a cache line of its own: the line the helper spins on is written once
  // per call, never by the caller's other work.
  struct alignas(64) Helper
  {
    alignas(64) std::atomic<long> posted{0}; // jobs posted (the caller writes)
    alignas(64) std::atomic<long> done{0}; // jobs finished (the helper writes)
    int code = 0;
    alignas(64) std::atomic_flag owned = ATOMIC_FLAG_INIT; // a caller is using the helper
    Team * team = nullptr;
    const double *q = nullptr, *v = nullptr, *tau = nullptr;
    double * out = nullptr;
    size_t first = 0, last = 0;
    alignas(64) std::mutex mu;
    std::condition_variable cv;

    void loop()
    {
      long seen = 0;
      for (;;)
      {
        auto since = std::chrono::steady_clock::now();
        long job;
        unsigned spins = 0;
        while ((job = posted.load(std::memory_order_acquire)) == seen)
        {
          if (++spins % 1024 == 0 && std::chrono::steady_clock::now() - since > SPIN)
          {
            std::unique_lock<std::mutex> lock(mu);
            cv.wait(lock, [&] { return posted.load(std::memory_order_acquire) != seen; });
            since = std::chrono::steady_clock::now();
          }
          relax();
        }
        seen = job;
        code = aba_range(team, first, last, q, v, tau, out);
        done.store(seen, std::memory_order_release);
      }
    }
  };

  std::mutex helper_mu;
  std::atomic<Helper *> the_helper{nullptr};

  // In a forked child the parent's helper thread does not exist: start another.
  void forget_helper()
  {
    the_helper.store(nullptr, std::memory_order_relaxed);
  }

  // This process's helper, started on first use (again in a forked child); null if
  // no thread can be started.
  Helper * helper()
  {
    Helper * h = the_helper.load(std::memory_order_acquire);
    if (h != nullptr)
      return h;
    std::lock_guard<std::mutex> lock(helper_mu);
    h = the_helper.load(std::memory_order_acquire);
    if (h == nullptr)
    {
      try
      {
        static const int registered = pthread_atfork(nullptr, nullptr, forget_helper);
        (void)registered;
        h = new Helper(); // a parent's helper is left as it is: its thread is not ours
        std::thread([h] { h->loop(); }).detach();
        the_helper.store(h, std::memory_order_release);
      }
      catch (...)
      {
        return nullptr;
      }
    }
    return h;
  }
} // namespace

extern "C" {

// Version of this interface; build.py checks it after loading the library.
int elteam_shim_version()
{
  return 3;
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
// doubles. Returns 0, or 1 if Pinocchio threw. A split handle runs its two halves on
// two threads (one thread when another caller has the helper).
int elteam_aba(void * handle, const double * q, const double * v, const double * tau, double * out)
{
  Team * team = static_cast<Team *>(handle);
  const size_t n = team->chunks.size();
  if (team->split > 0 && team->split < n)
  {
    Helper * h = helper();
    if (h != nullptr && !h->owned.test_and_set(std::memory_order_acquire))
    {
      h->team = team;
      h->q = q;
      h->v = v;
      h->tau = tau;
      h->out = out;
      h->first = team->split;
      h->last = n;
      const long job = h->posted.load(std::memory_order_relaxed) + 1;
      {
        std::lock_guard<std::mutex> lock(h->mu);
        h->posted.store(job, std::memory_order_release);
      }
      h->cv.notify_one();
      int code = aba_range(team, 0, team->split, q, v, tau, out);
      while (h->done.load(std::memory_order_acquire) != job)
        relax();
      code |= h->code;
      h->owned.clear(std::memory_order_release);
      return code;
    }
  }
  return aba_range(team, 0, n, q, v, tau, out);
}

// Run aba on two threads from chunk `chunk` on (0: on one). Returns 0, or -1 when
// `chunk` is not a chunk boundary inside the handle.
int elteam_split(void * handle, long chunk)
{
  Team * team = static_cast<Team *>(handle);
  if (chunk < 0 || static_cast<size_t>(chunk) >= team->chunks.size())
    return -1;
  team->split = static_cast<size_t>(chunk);
  return 0;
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
