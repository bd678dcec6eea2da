// A minimal PNG writer: 8-bit RGB, per-row filter chosen by the usual minimum-sum-of-absolute-
// differences heuristic, zlib stream of one fixed-Huffman deflate block with a hash-chain LZ77
// match finder. Our own, so the sample renderer needs nothing beyond the C++ standard library;
// the images it writes are mostly flat colour, which this compresses well enough.
#ifndef KDRAY_EXAMPLES_PNG_H
#define KDRAY_EXAMPLES_PNG_H

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

namespace png {

inline uint32_t crc32(const uint8_t *data, size_t n, uint32_t crc = 0) {
    static const std::vector<uint32_t> table = [] {
        std::vector<uint32_t> t(256);
        for (uint32_t i = 0; i < 256; i++) {
            uint32_t c = i;
            for (int k = 0; k < 8; k++) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
            t[i] = c;
        }
        return t;
    }();
    crc = ~crc;
    for (size_t i = 0; i < n; i++) crc = table[(crc ^ data[i]) & 0xFF] ^ (crc >> 8);
    return ~crc;
}

inline uint32_t adler32(const uint8_t *data, size_t n) {
    uint32_t a = 1, b = 0;
    for (size_t i = 0; i < n; i++) {
        a = (a + data[i]) % 65521u;
        b = (b + a) % 65521u;
    }
    return (b << 16) | a;
}

namespace detail {

// Deflate writes bits LSB first; Huffman codes go in MSB first, hence the reversal in `code`.
struct BitWriter {
    std::vector<uint8_t> out;
    uint64_t acc = 0;
    int nbits = 0;
    void bits(uint32_t value, int n) {
        acc |= uint64_t(value) << nbits;
        nbits += n;
        while (nbits >= 8) {
            out.push_back(uint8_t(acc));
            acc >>= 8;
            nbits -= 8;
        }
    }
    void code(uint32_t c, int len) {
        uint32_t r = 0;
        for (int i = 0; i < len; i++) r |= ((c >> i) & 1u) << (len - 1 - i);
        bits(r, len);
    }
    void flush() {
        if (nbits > 0) out.push_back(uint8_t(acc));
        acc = 0;
        nbits = 0;
    }
};

// The fixed literal/length code of RFC 1951, 3.2.6.
inline void literal_length(BitWriter &w, int sym) {
    if (sym < 144) w.code(0x30 + sym, 8);
    else if (sym < 256) w.code(0x190 + (sym - 144), 9);
    else if (sym < 280) w.code(sym - 256, 7);
    else w.code(0xC0 + (sym - 280), 8);
}

inline void match(BitWriter &w, int len, int dist) {
    static const int len_base[29] = {3,  4,  5,  6,  7,  8,  9,  10, 11,  13,  15,  17,  19,  23, 27,
                                     31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258};
    static const int len_extra[29] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2,
                                      2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0};
    static const int dist_base[30] = {1,    2,    3,    4,    5,    7,     9,     13,    17,  25,
                                      33,   49,   65,   97,   129,  193,   257,   385,   513, 769,
                                      1025, 1537, 2049, 3073, 4097, 6145,  8193,  12289, 16385, 24577};
    static const int dist_extra[30] = {0, 0, 0, 0, 1, 1, 2, 2,  3,  3,  4,  4,  5,  5,  6,
                                       6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13, 13};
    int l = 28;
    while (len_base[l] > len) l--;
    literal_length(w, 257 + l);
    if (len_extra[l]) w.bits(uint32_t(len - len_base[l]), len_extra[l]);
    int d = 29;
    while (dist_base[d] > dist) d--;
    w.code(uint32_t(d), 5);
    if (dist_extra[d]) w.bits(uint32_t(dist - dist_base[d]), dist_extra[d]);
}

inline std::vector<uint8_t> zlib_compress(const std::vector<uint8_t> &in) {
    const int kWindow = 32768, kMinMatch = 3, kMaxMatch = 258, kMaxChain = 48;
    const int kHashBits = 15;
    BitWriter w;
    w.out.push_back(0x78);  // CM = 8 (deflate), CINFO = 7 (32K window)
    w.out.push_back(0x01);  // FLEVEL 0; 0x7801 is a multiple of 31 as FCHECK requires
    w.bits(1, 1);           // BFINAL
    w.bits(1, 2);           // BTYPE = 01, fixed Huffman codes
    const int n = int(in.size());
    std::vector<int> head(size_t(1) << kHashBits, -1), prev(size_t(kWindow), -1);
    auto hash = [&](int i) {
        uint32_t h = uint32_t(in[size_t(i)]) | uint32_t(in[size_t(i) + 1]) << 8 | uint32_t(in[size_t(i) + 2]) << 16;
        return int((h * 2654435761u) >> (32 - kHashBits));
    };
    auto insert = [&](int i) {
        if (i + kMinMatch > n) return;
        int h = hash(i);
        prev[size_t(i % kWindow)] = head[size_t(h)];
        head[size_t(h)] = i;
    };
    int i = 0;
    while (i < n) {
        int best_len = 0, best_dist = 0;
        if (i + kMinMatch <= n) {
            int cand = head[size_t(hash(i))];
            int limit = std::min(kMaxMatch, n - i);
            for (int chain = 0; cand >= 0 && i - cand <= kWindow - 1 && chain < kMaxChain; chain++) {
                int l = 0;
                while (l < limit && in[size_t(cand + l)] == in[size_t(i + l)]) l++;
                if (l > best_len) {
                    best_len = l;
                    best_dist = i - cand;
                    if (l == limit) break;
                }
                int next = prev[size_t(cand % kWindow)];
                if (next >= cand) break;  // slot reused by a newer position: chain ends
                cand = next;
            }
        }
        if (best_len >= kMinMatch) {
            match(w, best_len, best_dist);
            for (int k = 0; k < best_len; k++) insert(i + k);
            i += best_len;
        } else {
            literal_length(w, in[size_t(i)]);
            insert(i);
            i++;
        }
    }
    literal_length(w, 256);  // end of block
    w.flush();
    uint32_t a = adler32(in.data(), in.size());
    for (int s = 24; s >= 0; s -= 8) w.out.push_back(uint8_t(a >> s));
    return w.out;
}

inline int paeth(int a, int b, int c) {
    int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
    return (pa <= pb && pa <= pc) ? a : (pb <= pc ? b : c);
}

inline void put32(std::vector<uint8_t> &v, uint32_t x) {
    for (int s = 24; s >= 0; s -= 8) v.push_back(uint8_t(x >> s));
}

inline void chunk(std::vector<uint8_t> &file, const char *type, const std::vector<uint8_t> &data) {
    put32(file, uint32_t(data.size()));
    size_t start = file.size();
    file.insert(file.end(), type, type + 4);
    file.insert(file.end(), data.begin(), data.end());
    put32(file, crc32(file.data() + start, file.size() - start));
}

}  // namespace detail

// The PNG file for `rgb` (width*height*3 bytes, rows top to bottom).
inline std::vector<uint8_t> encode_rgb(const std::vector<uint8_t> &rgb, int width, int height) {
    using namespace detail;
    const size_t stride = size_t(width) * 3;
    std::vector<uint8_t> raw;
    raw.reserve((stride + 1) * size_t(height));
    std::vector<uint8_t> best(stride), cur(stride);
    for (int y = 0; y < height; y++) {
        const uint8_t *row = rgb.data() + size_t(y) * stride;
        const uint8_t *up = y > 0 ? row - stride : nullptr;
        long best_cost = -1;
        int best_filter = 0;
        for (int f = 0; f < 5; f++) {
            long cost = 0;
            for (size_t i = 0; i < stride; i++) {
                int a = i >= 3 ? row[i - 3] : 0, b = up ? up[i] : 0, c = (up && i >= 3) ? up[i - 3] : 0;
                int pred = f == 0 ? 0 : f == 1 ? a : f == 2 ? b : f == 3 ? (a + b) / 2 : paeth(a, b, c);
                cur[i] = uint8_t(row[i] - pred);
                cost += std::abs(int(int8_t(cur[i])));
            }
            if (best_cost < 0 || cost < best_cost) {
                best_cost = cost;
                best_filter = f;
                best.swap(cur);
            }
        }
        raw.push_back(uint8_t(best_filter));
        raw.insert(raw.end(), best.begin(), best.end());
    }
    std::vector<uint8_t> file = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
    std::vector<uint8_t> ihdr;
    put32(ihdr, uint32_t(width));
    put32(ihdr, uint32_t(height));
    ihdr.insert(ihdr.end(), {8, 2, 0, 0, 0});  // 8 bits, RGB, deflate, adaptive filters, no interlace
    chunk(file, "IHDR", ihdr);
    chunk(file, "IDAT", zlib_compress(raw));
    chunk(file, "IEND", {});
    return file;
}

// Writes the PNG; on failure returns false with a reason in `error`.
inline bool write_rgb(const std::string &path, const std::vector<uint8_t> &rgb, int width, int height,
                      std::string &error) {
    std::vector<uint8_t> file = encode_rgb(rgb, width, height);
    FILE *f = std::fopen(path.c_str(), "wb");
    if (!f) {
        error = "cannot open " + path + " for writing";
        return false;
    }
    bool ok = std::fwrite(file.data(), 1, file.size(), f) == file.size();
    ok = (std::fclose(f) == 0) && ok;
    if (!ok) error = "cannot write " + path;
    return ok;
}

}  // namespace png

#endif
