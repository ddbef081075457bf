// OpenVDB peer of benchmarks/particles_bench.py: tools::ParticlesToLevelSet rasterises spheres
// (positions and radii in world units, read from a float32 file x y z r per sphere) into a
// narrow-band level set of half-width W voxels, voxel size DX, and prints time and peak RSS.
// With VDSL (records i j k int32, value float32: vdsl's active voxels in OpenVDB's index space,
// voxel (i,j,k) centred at (i,j,k) * DX) it then compares the two grids voxel by voxel, streaming
// (vdsl is positive inside: v_vdsl = -v_openvdb).
#include <openvdb/openvdb.h>
#include <openvdb/tools/ParticlesToLevelSet.h>
#include <openvdb/tools/LevelSetUtil.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <sys/resource.h>
#include <cmath>
#include <string>
#include <vector>

struct Spheres {
    using PosType = openvdb::Vec3R;
    std::vector<float> d;   // x y z r
    size_t size() const { return d.size() / 4; }
    void getPos(size_t n, openvdb::Vec3R &p) const { p = openvdb::Vec3R(d[4 * n], d[4 * n + 1], d[4 * n + 2]); }
    void getPosRad(size_t n, openvdb::Vec3R &p, openvdb::Real &r) const {
        getPos(n, p);
        r = d[4 * n + 3];
    }
    void getPosRadVel(size_t n, openvdb::Vec3R &p, openvdb::Real &r, openvdb::Vec3R &v) const {
        getPosRad(n, p, r);
        v = openvdb::Vec3R(0);
    }
    void getAtt(size_t, openvdb::Index32 &a) const { a = 0; }
};

static double peak_rss_mb() {
    struct rusage u;
    getrusage(RUSAGE_SELF, &u);
    return u.ru_maxrss / 1024.0;
}

int main(int argc, char **argv) {
    if (argc < 5) {
        std::fprintf(stderr, "usage: %s spheres.f32 DX W VDSL|-\n", argv[0]);
        return 2;
    }
    openvdb::initialize();
    Spheres s;
    {
        FILE *f = std::fopen(argv[1], "rb");
        if (!f) return 3;
        std::fseek(f, 0, SEEK_END);
        long n = std::ftell(f);
        std::fseek(f, 0, SEEK_SET);
        s.d.resize(n / 4);
        if (std::fread(s.d.data(), 4, s.d.size(), f) != s.d.size()) return 4;
        std::fclose(f);
    }
    const double dx = std::atof(argv[2]), w = std::atof(argv[3]);
    const double rss0 = peak_rss_mb();
    auto t0 = std::chrono::steady_clock::now();
    openvdb::FloatGrid::Ptr grid = openvdb::createLevelSet<openvdb::FloatGrid>(dx, w);
    openvdb::tools::ParticlesToLevelSet<openvdb::FloatGrid> raster(*grid);
    raster.setRmin(0.5);
    raster.rasterizeSpheres(s);
    raster.finalize(true);
    auto t1 = std::chrono::steady_clock::now();
    const double secs = std::chrono::duration<double>(t1 - t0).count();
    const double rss = peak_rss_mb();
    size_t active = grid->activeVoxelCount(), matched = 0, missing = 0, edge = 0;
    double maxdiff = 0;
    if (std::string(argv[4]) != "-") {
        // vdsl voxels not active here (or active here, not there) may only sit on the band's
        // edge, where |v| = W DX to float rounding
        FILE *in = std::fopen(argv[4], "rb");
        if (!in) return 5;
        auto acc = grid->getConstAccessor();
        struct Rec { int32_t i, j, k; float v; } r[4096];
        size_t got;
        const double e = w * dx;
        while ((got = std::fread(r, sizeof(Rec), 4096, in)) > 0)
            for (size_t q = 0; q < got; q++) {
                const openvdb::Coord c(r[q].i, r[q].j, r[q].k);
                float v;
                if (acc.probeValue(c, v)) {
                    matched++;
                    const double d = std::fabs((double)v + (double)r[q].v);
                    if (d > maxdiff) maxdiff = d;
                } else {
                    missing++;
                    if (std::fabs(std::fabs((double)r[q].v) - e) < 1e-5 * e) edge++;
                }
            }
        std::fclose(in);
    }
    std::printf("{\"seconds\": %.4f, \"peak_rss_mb\": %.1f, \"rss_before_mb\": %.1f, "
                "\"active\": %zu, \"mem_bytes\": %zu, \"leaves\": %zu, \"ignored\": %zu, "
                "\"matched\": %zu, \"vdsl_only\": %zu, \"vdsl_only_on_edge\": %zu, "
                "\"max_abs_diff\": %.3g}\n",
                secs, rss, rss0, active, (size_t)grid->memUsage(),
                (size_t)grid->tree().leafCount(), (size_t)raster.getMinCount(), matched, missing,
                edge, maxdiff);
    return 0;
}
