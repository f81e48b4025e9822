#include "table_memory.h"

#include <sys/mman.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <map>
#include <new>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"

// No-ops unless built with AddressSanitizer.
#include <sanitizer/asan_interface.h>

namespace handlift::internal {
namespace {

constexpr size_t kAlignment = 64;

// Maps one 2 MiB-aligned chunk advised for huge pages; null if refused.
std::byte* MapChunk() {
  // Over-map by a chunk and trim: a huge page can only back a 2 MiB-aligned
  // range.
  const size_t span = 2 * kTableChunkBytes;
  void* raw = mmap(nullptr, span, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (raw == MAP_FAILED) return nullptr;
  const auto start = reinterpret_cast<uintptr_t>(raw);
  const uintptr_t aligned = (start + kTableChunkBytes - 1) & ~(uintptr_t{kTableChunkBytes} - 1);
  const uintptr_t end = start + span, chunk_end = aligned + kTableChunkBytes;
  if (aligned > start) munmap(raw, aligned - start);
  if (end > chunk_end) munmap(reinterpret_cast<void*>(chunk_end), end - chunk_end);
  // Advisory: where THP is off the call fails and 4 KiB pages serve.
  madvise(reinterpret_cast<void*>(aligned), kTableChunkBytes, MADV_HUGEPAGE);
  // Under ASan a chunk is poisoned but for its live blocks, so that reads
  // past a table or of a freed one are caught as they are on the heap.
  ASAN_POISON_MEMORY_REGION(reinterpret_cast<void*>(aligned), kTableChunkBytes);
  return reinterpret_cast<std::byte*>(aligned);
}

// A chunk cut into equal slots.
struct Chunk {
  std::byte* base = nullptr;
  size_t slot_bytes = 0;
  std::vector<uint32_t> free_slots;  // never used ones included
  uint32_t live = 0;
};

class TableArena {
 public:
  std::shared_ptr<std::byte> Allocate(size_t bytes) {
    const size_t size = std::max<size_t>(bytes, 1);
    const size_t slot = (size + kAlignment - 1) & ~(kAlignment - 1);
    if (slot <= kTableChunkBytes) {
      Chunk* chunk = nullptr;
      uint32_t index = 0;
      {
        absl::MutexLock lock(&mu_);
        chunk = ChunkWithFreeSlotLocked(slot);
        if (chunk != nullptr) {
          index = chunk->free_slots.back();
          chunk->free_slots.pop_back();
          ++chunk->live;
        }
      }
      if (chunk != nullptr) {
        std::byte* p = chunk->base + size_t{index} * slot;
        ASAN_UNPOISON_MEMORY_REGION(p, bytes);
        // A slot may have held a freed table; fresh pages are zero anyway.
        std::memset(p, 0, bytes);
        return std::shared_ptr<std::byte>(p,
                                          [this, chunk, index](std::byte*) { Free(chunk, index); });
      }
    }
    auto* p = static_cast<std::byte*>(::operator new (size, std::align_val_t{kAlignment}));
    std::memset(p, 0, size);
    return std::shared_ptr<std::byte>(
        p, [](std::byte* q) { ::operator delete (q, std::align_val_t{kAlignment}); });
  }

  size_t chunks() {
    absl::MutexLock lock(&mu_);
    size_t n = 0;
    for (const auto& [slot, chunks] : by_slot_) n += chunks.size();
    return n;
  }

 private:
  // The fullest chunk of this slot size with a free slot (packing new
  // blocks where others live lets emptier chunks drain and go), else a new
  // one; null if mapping fails.
  Chunk* ChunkWithFreeSlotLocked(size_t slot) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    std::vector<std::unique_ptr<Chunk>>& chunks = by_slot_[slot];
    Chunk* best = nullptr;
    for (const auto& c : chunks) {
      if (!c->free_slots.empty() &&
          (best == nullptr || c->free_slots.size() < best->free_slots.size())) {
        best = c.get();
      }
    }
    if (best != nullptr) return best;
    std::byte* base = MapChunk();
    if (base == nullptr) return nullptr;
    auto chunk = std::make_unique<Chunk>();
    chunk->base = base;
    chunk->slot_bytes = slot;
    const auto slots = static_cast<uint32_t>(kTableChunkBytes / slot);
    // Handed out from the front.
    for (uint32_t i = slots; i-- > 0;) chunk->free_slots.push_back(i);
    chunks.push_back(std::move(chunk));
    return chunks.back().get();
  }

  void Free(Chunk* chunk, uint32_t index) {
    absl::MutexLock lock(&mu_);
    ASAN_POISON_MEMORY_REGION(chunk->base + size_t{index} * chunk->slot_bytes, chunk->slot_bytes);
    chunk->free_slots.push_back(index);
    if (--chunk->live > 0) return;
    // Unpoisoned first: whatever is mapped at these addresses next is not
    // ours.
    ASAN_UNPOISON_MEMORY_REGION(chunk->base, kTableChunkBytes);
    munmap(chunk->base, kTableChunkBytes);
    std::vector<std::unique_ptr<Chunk>>& chunks = by_slot_[chunk->slot_bytes];
    chunks.erase(
        std::find_if(chunks.begin(), chunks.end(),
                     [chunk](const std::unique_ptr<Chunk>& c) { return c.get() == chunk; }));
  }

  absl::Mutex mu_;
  std::map<size_t, std::vector<std::unique_ptr<Chunk>>> by_slot_ ABSL_GUARDED_BY(mu_);
};

TableArena& Arena() {
  static auto* arena = new TableArena;
  return *arena;
}

}  // namespace

std::shared_ptr<std::byte> AllocateTableMemory(size_t bytes) { return Arena().Allocate(bytes); }

size_t LiveTableChunks() { return Arena().chunks(); }

}  // namespace handlift::internal
