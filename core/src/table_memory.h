// Memory for the finger lookup tables. Private to core/.
//
// A server holds a table set per user (~0.9 MiB), too many to stay cached,
// and a lift reads a few cells of one at random. Allocated from the general
// heap, those tables sit on 4 KiB pages: every lookup in a cold table is a
// TLB miss as well as a cache miss, and a host that watches memory access
// page by page (Linux DAMON on physical addresses, docs/performance.md)
// finds hundreds of MiB of pages each touched now and then, splits its
// regions over them and spends its bursts of CPU on them. Blocks from here
// come out of 2 MiB chunks that the kernel is asked (madvise MADV_HUGEPAGE)
// to back by transparent huge pages, so the tables of about two users share
// one page-table entry and look to such a monitor like any hot memory.
//
// Where transparent huge pages are off, or the request is refused, the
// chunks are ordinary anonymous memory and everything works as before.
#ifndef HANDLIFT_CORE_SRC_TABLE_MEMORY_H_
#define HANDLIFT_CORE_SRC_TABLE_MEMORY_H_

#include <cstddef>
#include <memory>

namespace handlift::internal {

// The chunk size: one x86-64 / arm64 (4 KiB granule) huge page.
inline constexpr size_t kTableChunkBytes = size_t{2} << 20;

// Returns `bytes` (> 0) of zero-filled memory aligned to 64 bytes. The
// block stays valid while the returned pointer or any copy of it lives.
//
// Chunks are slabs: each holds blocks of one size only, and a freed block's
// slot serves the next block of that size, so however tables of users come
// and go, the chunks of a size never outnumber what the most blocks of that
// size ever live at once needed. A chunk is unmapped when its last block
// goes. Blocks larger than a chunk, and every block when mapping a chunk
// fails, come from operator new instead. Under AddressSanitizer, the bytes
// of a chunk outside its live blocks are poisoned. Thread-safe. Never returns null
// (operator new's bad_alloc aside).
std::shared_ptr<std::byte> AllocateTableMemory(size_t bytes);

// Mapped chunks (for tests and diagnostics). Thread-safe.
size_t LiveTableChunks();

}  // namespace handlift::internal

#endif  // HANDLIFT_CORE_SRC_TABLE_MEMORY_H_
