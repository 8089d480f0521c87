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
// A handle on two threads (elteam_threads) shares each aba call's chunks between the
// caller and the process's one helper thread (see Helper). The helper spins between
// calls (a stage comes every few microseconds) and sleeps once none has come for
// SPIN; a forked child starts its own. Each chunk has its own Data and its own part
// of out, so the result is the same bits whoever runs it.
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
    bool shared = false; // aba calls share their chunks with the helper thread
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

  // The chunks of one aba call, shared by the caller and the helper: the caller takes
  // them from the front, the helper from the back, until they meet, so a helper that
  // starts late (or runs slower) takes fewer, and each thread keeps its own chunks
  // (their Data stay in its cache) when both keep pace. The claim word holds the
  // call's number (bits 32-63), the next chunk from the front (16-31) and one past
  // the next from the back (0-15). The call's arrays are written only while no call
  // is open (front == back), before the word that opens the next.
  const unsigned long long FRONT = 1ull << 16;

  struct alignas(64) Helper
  {
    alignas(64) std::atomic<unsigned long long> claim{0};
    alignas(64) std::atomic<long> finished{0}; // chunks the helper finished, this call
    std::atomic<int> errors{0}; // their codes, or-ed
    alignas(64) std::atomic<long> posted{0}; // calls opened (wakes a sleeping helper)
    alignas(64) std::atomic_flag owned = ATOMIC_FLAG_INIT; // a caller is using the helper
    std::atomic<Team *> team{nullptr};
    std::atomic<const double *> q{nullptr}, v{nullptr}, tau{nullptr};
    std::atomic<double *> out{nullptr};
    alignas(64) std::mutex mu;
    std::condition_variable cv;

    // Take chunks from the back of the open call while there are any.
    void take()
    {
      unsigned long long w = claim.load(std::memory_order_acquire);
      for (;;)
      {
        const unsigned long long front = (w >> 16) & 0xffff, back = w & 0xffff;
        if (front >= back)
          return;
        Team * t = team.load(std::memory_order_relaxed);
        const double *qq = q.load(std::memory_order_relaxed), *vv = v.load(std::memory_order_relaxed),
                     *tt = tau.load(std::memory_order_relaxed);
        double * oo = out.load(std::memory_order_relaxed);
        if (!claim.compare_exchange_weak(w, w - 1, std::memory_order_acq_rel, std::memory_order_acquire))
          continue; // w is reloaded
        // the word did not change since it was read: the call, and its arrays, are still open
        const int code = aba_range(t, back - 1, back, qq, vv, tt, oo);
        if (code)
          errors.fetch_or(code, std::memory_order_relaxed);
        finished.fetch_add(1, std::memory_order_release);
        w = claim.load(std::memory_order_acquire);
      }
    }

    void loop()
    {
      long seen = 0;
      for (;;)
      {
        auto since = std::chrono::steady_clock::now();
        unsigned spins = 0;
        for (;;)
        {
          const unsigned long long w = claim.load(std::memory_order_acquire);
          if (((w >> 16) & 0xffff) < (w & 0xffff))
            break; // an open call with chunks left
          if (++spins % 1024 == 0 && std::chrono::steady_clock::now() - since > SPIN)
          {
            std::unique_lock<std::mutex> lock(mu);
            cv.wait(lock, [&] { return posted.load(std::memory_order_acquire) != seen; });
            seen = posted.load(std::memory_order_acquire);
            since = std::chrono::steady_clock::now();
          }
          relax();
        }
        take();
      }
    }

    // One aba call on both threads: the caller's part, then the wait for the helper's.
    int run(Team * t, const double * q_, const double * v_, const double * tau_, double * out_)
    {
      const unsigned long long n = t->chunks.size();
      team.store(t, std::memory_order_relaxed);
      q.store(q_, std::memory_order_relaxed);
      v.store(v_, std::memory_order_relaxed);
      tau.store(tau_, std::memory_order_relaxed);
      out.store(out_, std::memory_order_relaxed);
      finished.store(0, std::memory_order_relaxed);
      errors.store(0, std::memory_order_relaxed);
      const unsigned long long call = (claim.load(std::memory_order_relaxed) >> 32) + 1;
      claim.store((call << 32) | n, std::memory_order_release); // opened: front 0, back n
      {
        std::lock_guard<std::mutex> lock(mu);
        posted.fetch_add(1, std::memory_order_release);
      }
      cv.notify_one();
      int code = 0;
      long mine = 0;
      unsigned long long w = claim.load(std::memory_order_acquire);
      for (;;)
      {
        const unsigned long long front = (w >> 16) & 0xffff, back = w & 0xffff;
        if (front >= back)
          break;
        if (!claim.compare_exchange_weak(w, w + FRONT, std::memory_order_acq_rel, std::memory_order_acquire))
          continue;
        code |= aba_range(t, front, front + 1, q_, v_, tau_, out_);
        ++mine;
        w = claim.load(std::memory_order_acquire);
      }
      while (mine + finished.load(std::memory_order_acquire) < static_cast<long>(n))
        relax();
      return code | errors.load(std::memory_order_relaxed);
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
// doubles. Returns 0, or 1 if Pinocchio threw. A handle on two threads shares the
// chunks with the helper (it runs them all when another caller has the helper).
int elteam_aba(void * handle, const double * q, const double * v, const double * tau, double * out)
{
  Team * team = static_cast<Team *>(handle);
  const size_t n = team->chunks.size();
  if (team->shared)
  {
    Helper * h = helper();
    if (h != nullptr && !h->owned.test_and_set(std::memory_order_acquire))
    {
      const int code = h->run(team, q, v, tau, out);
      h->owned.clear(std::memory_order_release);
      return code;
    }
  }
  return aba_range(team, 0, n, q, v, tau, out);
}

// Run aba on 1 or 2 threads. Returns 0, or -1 for another count, or 2 threads for a
// handle of fewer than 2 chunks.
int elteam_threads(void * handle, long threads)
{
  Team * team = static_cast<Team *>(handle);
  if (threads != 1 && (threads != 2 || team->chunks.size() < 2 || team->chunks.size() > 0xffff))
    return -1;
  team->shared = threads == 2;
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
