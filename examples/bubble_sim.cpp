// bubble_sim — one closed-loop exploration run: scene x sensor x planner x seed
// -> a results folder (summary.json, timeline.csv, trajectory.csv).
//
//   bubble_sim --scene building --sensor avia --planner bubble --seed 1 --out results/run1
//   python3 benchmarks/plot.py results/run1 --out results/run1/explored_volume.png
//
// The agent comes from makeAgent() (bubble_sim_agent.cpp). The only planner
// that does not need bubble::explorer is `oracle-test-double`: a test double
// that plans on the ground truth (never a default, for trying the simulator).
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <sys/stat.h>

#include "bubble/core/error.hpp"
#include "bubble/sim/sim.hpp"
#include "bubble_sim_agent.hpp"
#include "oracle_test_agent.hpp"

namespace {
// SIGINT / SIGTERM end the run early; the results so far are still written
// (status "cancelled").
volatile std::sig_atomic_t g_stop = 0;
extern "C" void onStopSignal(int) { g_stop = 1; }
}  // namespace

namespace {

struct Options {
  std::string scene = "building";
  std::string sensor = "avia";
  std::string planner = "bubble";
  std::uint64_t seed = 1;
  std::string out;
  double time_limit_s = 1200.0;
  double v_max_mps = 2.5;
  double free_range_m = -1.0;  ///< < 0: the explorer's default
  std::vector<std::pair<std::string, std::string>> params;  ///< --param NAME=VALUE
  bool quiet = false;
  double no_return_range_m = 0.0;  ///< --no-return-range M (LidarParams::no_return_range_m)
  std::size_t unknown_sample = 0;  ///< --unknown-sample N: write ~N unexplored cells (0 = off)
};

const char* kUsage =
    "usage: bubble_sim [--scene building|forest|pillars|FILE] [--sensor avia|mid360]\n"
    "                  [--planner bubble|fuel|greedy|oracle-test-double] [--seed N] --out DIR\n"
    "                  [--time-limit S] [--v-max MPS] [--free-range M] [--param NAME=VALUE]... [--quiet]\n"
    "                  [--no-return-range M] [--unknown-sample N]\n"
    "  FILE: .pcd .ply .stl .bt (exploration box = the data's bounds, start searched)\n"
    "  --free-range M: the explorer clears free space to M metres along each ray\n"
    "                  (ExplorerParams::map_free_space_range_m, default 10; 0 = sensor range)\n"
    "  --param NAME=VALUE: set an ExplorerParams field (bubble/fuel/greedy), e.g.\n"
    "                  --param fly_through=false --param lambda_per_m=0.3 (names: --param help)\n"
    "  --no-return-range M: a ray without a hit returns a marker point at M metres (> the\n"
    "                  sensor's 30 m range: the map clears free space along it, no hit);\n"
    "                  0 = only hits are returned (default; the sky is never observed)\n"
    "  --unknown-sample N: also write DIR/unknown_sample.csv, about N explorable cells the\n"
    "                  agent never observed (x,y,z, ground-truth clearance to the nearest\n"
    "                  obstacle cell, -1 if none within 0.5 m)\n";

struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

double parseNumber(const std::string& flag, const std::string& v) {
  char* end = nullptr;
  const double x = std::strtod(v.c_str(), &end);
  if (v.empty() || *end != '\0' || !std::isfinite(x)) throw UsageError(flag + " expects a number, got '" + v + "'");
  return x;
}

Options parseArgs(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::cout << kUsage;
      std::exit(0);
    }
    if (a == "--quiet") {
      o.quiet = true;
      continue;
    }
    if (i + 1 >= argc) throw UsageError("missing value after " + a);
    const std::string v = argv[++i];
    if (a == "--scene") {
      o.scene = v;
    } else if (a == "--sensor") {
      if (v != "avia" && v != "mid360") throw UsageError("--sensor must be avia or mid360, got '" + v + "'");
      o.sensor = v;
    } else if (a == "--planner") {
      if (v != "bubble" && v != "fuel" && v != "greedy" && v != "oracle-test-double")
        throw UsageError("--planner must be bubble, fuel, greedy or oracle-test-double, got '" + v + "'");
      o.planner = v;
    } else if (a == "--seed") {
      const double s = parseNumber(a, v);
      if (s < 0 || s != std::floor(s) || s > 9.0e15) throw UsageError("--seed expects a non-negative integer, got '" + v + "'");
      o.seed = static_cast<std::uint64_t>(s);
    } else if (a == "--out") {
      o.out = v;
    } else if (a == "--time-limit") {
      o.time_limit_s = parseNumber(a, v);
      if (o.time_limit_s <= 0) throw UsageError("--time-limit must be > 0, got '" + v + "'");
    } else if (a == "--v-max") {
      o.v_max_mps = parseNumber(a, v);
      if (o.v_max_mps <= 0 || o.v_max_mps > 20) throw UsageError("--v-max must be in (0, 20], got '" + v + "'");
    } else if (a == "--param") {
      const auto eq = v.find('=');
      if (v == "help") throw UsageError("--param names: " + bubble_sim::explorerParamNames());
      if (eq == std::string::npos || eq == 0) throw UsageError("--param expects NAME=VALUE, got '" + v + "'");
      o.params.emplace_back(v.substr(0, eq), v.substr(eq + 1));
    } else if (a == "--no-return-range") {
      o.no_return_range_m = parseNumber(a, v);
      // The range itself is checked by LidarParams::validate() (names the field).
    } else if (a == "--unknown-sample") {
      const double n = parseNumber(a, v);
      if (n < 0 || n != std::floor(n) || n > 1e8) throw UsageError("--unknown-sample expects an integer in [0, 1e8], got '" + v + "'");
      o.unknown_sample = static_cast<std::size_t>(n);
    } else if (a == "--free-range") {
      o.free_range_m = parseNumber(a, v);
      if (o.free_range_m < 0 || o.free_range_m > 1000)
        throw UsageError("--free-range must be in [0, 1000], got '" + v + "'");
    } else {
      throw UsageError("unknown argument '" + a + "'");
    }
  }
  if (o.out.empty()) throw UsageError("--out DIR is required");
  return o;
}

void makeDirs(const std::string& path) {
  std::string cur;
  std::stringstream ss(path);
  std::string part;
  if (!path.empty() && path[0] == '/') cur = "/";
  while (std::getline(ss, part, '/')) {
    if (part.empty()) continue;
    cur += part + "/";
    if (::mkdir(cur.c_str(), 0755) != 0 && errno != EEXIST)
      throw bubble::FileError("cannot create output folder '" + cur + "'");
  }
}

std::string jsonString(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') {
      o += '\\';
      o += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\u%04x", c);
      o += buf;
    } else {
      o += c;
    }
  }
  return o + "\"";
}

std::string num(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

std::ofstream openOut(const std::string& path) {
  std::ofstream f(path);
  if (!f) throw bubble::FileError("cannot write '" + path + "'");
  return f;
}

void writeResults(const Options& o, const bubble::sim::Scene& scene, const bubble::sim::RunResult& r) {
  makeDirs(o.out);
  {
    std::ofstream f = openOut(o.out + "/summary.json");
    f << "{\n";
    f << "  \"scene\": " << jsonString(scene.name) << ",\n";
    f << "  \"sensor\": " << jsonString(o.sensor) << ",\n";
    f << "  \"planner\": " << jsonString(o.planner) << ",\n";
    f << "  \"seed\": " << o.seed << ",\n";
    f << "  \"status\": " << jsonString(bubble::sim::toString(r.status)) << ",\n";
    f << "  \"finished\": " << (r.finished ? "true" : "false") << ",\n";
    f << "  \"collided\": " << (r.collided ? "true" : "false") << ",\n";
    f << "  \"completion_time_s\": " << num(r.completion_time_s) << ",\n";
    f << "  \"flight_distance_m\": " << num(r.flight_distance_m) << ",\n";
    f << "  \"coverage\": " << num(r.coverage) << ",\n";
    f << "  \"explored_volume_m3\": " << num(r.explored_volume_m3) << ",\n";
    f << "  \"explorable_volume_m3\": " << num(r.explorable_volume_m3) << ",\n";
    f << "  \"planner_time_mean_s\": " << num(r.planner_time.mean_s) << ",\n";
    f << "  \"planner_time_max_s\": " << num(r.planner_time.max_s) << ",\n";
    f << "  \"planner_time_p99_s\": " << num(r.planner_time.p99_s) << ",\n";
    f << "  \"planner_cpu_time_mean_s\": " << num(r.planner_cpu_time.mean_s) << ",\n";
    f << "  \"planner_cpu_time_max_s\": " << num(r.planner_cpu_time.max_s) << ",\n";
    f << "  \"plan_calls\": " << r.plan_calls << ",\n";
    f << "  \"replans\": " << r.replans << ",\n";
    f << "  \"no_plan_count\": " << r.no_plan_count << ",\n";
    auto stageMap = [&](const char* key, double bubble::sim::TimeStats::*field) {
      f << "  \"" << key << "\": {";
      for (std::size_t i = 0; i < r.stage_times.size(); ++i)
        f << (i ? ", " : "") << jsonString(r.stage_times[i].first) << ": " << num(r.stage_times[i].second.*field);
      f << "},\n";
    };
    stageMap("stage_time_mean_s", &bubble::sim::TimeStats::mean_s);
    stageMap("stage_time_max_s", &bubble::sim::TimeStats::max_s);
    stageMap("stage_time_p99_s", &bubble::sim::TimeStats::p99_s);
    f << "  \"time_limit_s\": " << num(o.time_limit_s) << ",\n";
    f << "  \"v_max_mps\": " << num(o.v_max_mps) << ",\n";
    f << "  \"scans\": " << r.scans << ",\n";
    f << "  \"limit_violations\": " << r.limit_violations << ",\n";
    f << "  \"max_speed_mps\": " << num(r.max_speed_mps) << ",\n";
    f << "  \"collision_position\": ";
    if (r.collided)
      f << "[" << num(r.collision_position.x()) << ", " << num(r.collision_position.y()) << ", "
        << num(r.collision_position.z()) << "],\n";
    else
      f << "null,\n";
    f << "  \"collision_obstacle\": ";
    if (r.collided && r.collision_obstacle.allFinite())
      f << "[" << num(r.collision_obstacle.x()) << ", " << num(r.collision_obstacle.y()) << ", "
        << num(r.collision_obstacle.z()) << "],\n  \"collision_obstacle_known\": "
        << (r.collision_obstacle_known ? "true" : "false") << ",\n";
    else
      f << "null,\n";
    f << "  \"wall_time_s\": " << num(r.wall_time_s) << ",\n";
    f << "  \"sim_overhead_s\": " << num(r.sim_overhead_s) << ",\n";
    f << "  \"agent_scan_time_s\": " << num(r.agent_scan_time_s) << ",\n";
    f << "  \"cpu_time_s\": " << num(r.cpu_time_s) << ",\n";
    f << "  \"realtime_factor\": " << num(r.wall_time_s > 0 ? r.completion_time_s / r.wall_time_s : 0.0) << ",\n";
    f << "  \"realtime_factor_cpu\": " << num(r.cpu_time_s > 0 ? r.completion_time_s / r.cpu_time_s : 0.0) << "\n";
    f << "}\n";
  }
  {
    std::ofstream f = openOut(o.out + "/timeline.csv");
    f << "t_s,explored_volume_m3,coverage,distance_m,planner_time_s\n";
    for (const auto& s : r.timeline)
      f << num(s.t_s) << ',' << num(s.explored_volume_m3) << ',' << num(s.coverage) << ',' << num(s.distance_m)
        << ',' << num(s.planner_time_s) << '\n';
  }
  {
    std::ofstream f = openOut(o.out + "/trajectory.csv");
    f << "t_s,x,y,z,yaw\n";
    for (const auto& s : r.trajectory)
      f << num(s.t_s) << ',' << num(s.position.x()) << ',' << num(s.position.y()) << ',' << num(s.position.z())
        << ',' << num(s.yaw_rad) << '\n';
  }
}

// --unknown-sample: the explorable cells the agent never observed, about n of
// them (every k-th in the set's order), with the ground-truth clearance (the
// distance to the nearest occupied cell, searched up to 0.5 m): tells
// unexplored regions from cells hidden next to obstacles.
void writeUnknownSample(const Options& o, const bubble::sim::Scene& scene, const bubble::sim::ExplorationAgent& agent) {
  const bubble::sim::ExplorableSet& e = scene.explorable;
  std::size_t unknown = 0;
  e.forEach([&](const bubble::Vec3i& k) { unknown += agent.isKnown(e.centre(k)) ? 0 : 1; });
  const std::size_t stride = std::max<std::size_t>(1, unknown / std::max<std::size_t>(1, o.unknown_sample));
  std::ofstream f = openOut(o.out + "/unknown_sample.csv");
  f << "x,y,z,clearance_m\n";
  const bubble::sim::VoxelGrid& g = scene.occupancy;
  const int reach = static_cast<int>(std::ceil(0.5 / g.resolution() - 1e-9));
  std::size_t i = 0;
  e.forEach([&](const bubble::Vec3i& k) {
    const bubble::Vec3d c = e.centre(k);
    if (agent.isKnown(c) || (i++ % stride) != 0) return;
    bubble::Vec3i gk;
    double best2 = std::numeric_limits<double>::infinity();
    if (g.keyOf(c, gk)) {
      for (int dz = -reach; dz <= reach; ++dz)
        for (int dy = -reach; dy <= reach; ++dy)
          for (int dx = -reach; dx <= reach; ++dx) {
            const double d2 = static_cast<double>(dx * dx + dy * dy + dz * dz);
            if (d2 < best2 && g.isOccupied(bubble::Vec3i(gk.x() + dx, gk.y() + dy, gk.z() + dz))) best2 = d2;
          }
    }
    const double clear = std::isfinite(best2) ? std::sqrt(best2) * g.resolution() : -1.0;
    f << num(c.x()) << ',' << num(c.y()) << ',' << num(c.z()) << ',' << num(clear) << '\n';
  });
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  try {
    o = parseArgs(argc, argv);
  } catch (const UsageError& e) {
    std::cerr << "bubble_sim: error: " << e.what() << " (see --help)\n";
    return 2;
  }
  try {
    // Fail on an unwritable output folder before a long run, not after it.
    makeDirs(o.out);
    const bool is_builtin = o.scene == "building" || o.scene == "forest" || o.scene == "pillars";
    if (!is_builtin && !std::ifstream(o.scene))
      throw bubble::FileError("scene '" + o.scene + "' is neither building|forest|pillars nor a readable file");
    if (!o.quiet) std::cout << "[bubble_sim] preparing scene " << o.scene << " (seed " << o.seed << ") ..." << std::endl;
    const bubble::sim::Scene scene = is_builtin ? bubble::sim::makeScene(o.scene, o.seed)
                                                : bubble::sim::loadSceneFile(o.scene);

    bubble::sim::LidarParams lp = o.sensor == "avia" ? bubble::sim::LidarParams::livoxAvia()
                                                     : bubble::sim::LidarParams::livoxMid360();
    lp.seed = o.seed;
    lp.no_return_range_m = o.no_return_range_m;
    const bubble::sim::LidarModel lidar(lp);
    bubble::sim::RunParams rp;
    rp.time_limit_s = o.time_limit_s;
    rp.vehicle.v_max_mps = o.v_max_mps;
    rp.seed = o.seed;

    std::unique_ptr<bubble::sim::ExplorationAgent> agent;
    if (o.planner == "oracle-test-double") {
      bubble::sim::test_doubles::OracleTestAgentParams op;
      op.v_max_mps = std::min(2.0, o.v_max_mps);
      op.radius_m = rp.vehicle.radius_m;
      agent = std::make_unique<bubble::sim::test_doubles::OracleTestAgent>(scene, op);
    } else {
      bubble_sim::AgentOptions ao;
      ao.exploration_box = scene.exploration_box;
      ao.lidar = lp;
      ao.vehicle = rp.vehicle;
      ao.seed = o.seed;
      ao.free_range_m = o.free_range_m;
      ao.params = o.params;
      agent = bubble_sim::makeAgent(o.planner, scene, ao);
    }

    const bool tty = ::isatty(STDOUT_FILENO) != 0;
    double next_line_s = 0.0;
    std::signal(SIGINT, onStopSignal);
    std::signal(SIGTERM, onStopSignal);
    rp.progress = [&](const bubble::sim::RunProgress& p) {
      if (g_stop) return false;
      if (o.quiet) return true;
      if (tty) {
        const int width = 30;
        const int filled = static_cast<int>(width * std::min(1.0, p.t_s / p.time_limit_s));
        std::printf("\r[%s%s] t %6.1f/%.0f s  coverage %5.1f%%  distance %7.1f m  replans %zu ",
                    std::string(static_cast<std::size_t>(filled), '#').c_str(),
                    std::string(static_cast<std::size_t>(width - filled), '.').c_str(), p.t_s, p.time_limit_s,
                    100.0 * p.coverage, p.distance_m, p.replans);
        std::fflush(stdout);
      } else if (p.t_s + 1e-9 >= next_line_s) {
        next_line_s += 30.0;
        std::printf("[bubble_sim] t=%.1f s coverage=%.1f%% distance=%.1f m replans=%zu wall=%.1f s\n", p.t_s,
                    100.0 * p.coverage, p.distance_m, p.replans, p.wall_time_s);
        std::fflush(stdout);
      }
      return true;
    };
    if (!o.quiet)
      std::cout << "[bubble_sim] " << scene.name << ": explorable " << scene.explorable.volume() << " m^3, sensor "
                << o.sensor << ", planner " << o.planner << ", time limit " << o.time_limit_s << " s" << std::endl;
    const bubble::sim::RunResult r = bubble::sim::runClosedLoop(scene, lidar, *agent, rp);
    if (tty && !o.quiet) std::printf("\n");
    writeResults(o, scene, r);
    if (o.unknown_sample > 0) writeUnknownSample(o, scene, *agent);
    if (!o.quiet) {
      std::printf("[bubble_sim] %s at t=%.1f s: coverage %.1f%%, explored %.0f of %.0f m^3, distance %.1f m, "
                  "planner mean %.1f ms / max %.1f ms (CPU mean %.1f ms), %zu replans, %.1fx real time (%.1fx per CPU "
                  "second)\n",
                  bubble::sim::toString(r.status), r.completion_time_s, 100.0 * r.coverage, r.explored_volume_m3,
                  r.explorable_volume_m3, r.flight_distance_m, 1e3 * r.planner_time.mean_s,
                  1e3 * r.planner_time.max_s, 1e3 * r.planner_cpu_time.mean_s, r.replans, r.wall_time_s > 0 ? r.completion_time_s / r.wall_time_s : 0.0,
                  r.cpu_time_s > 0 ? r.completion_time_s / r.cpu_time_s : 0.0);
      if (r.collided && r.collision_obstacle.allFinite())
        std::printf("[bubble_sim] contact at (%.2f, %.2f, %.2f) with the obstacle cell at (%.2f, %.2f, %.2f), "
                    "which the planner's map %s\n",
                    r.collision_position.x(), r.collision_position.y(), r.collision_position.z(),
                    r.collision_obstacle.x(), r.collision_obstacle.y(), r.collision_obstacle.z(),
                    r.collision_obstacle_known ? "knew" : "had not observed (unknown)");
      std::printf("[bubble_sim] results in %s/ (summary.json, timeline.csv, trajectory.csv)\n", o.out.c_str());
    }
    return r.collided || r.status == bubble::sim::RunStatus::AgentFailed ? 3 : 0;
  } catch (const std::exception& e) {
    std::cerr << "bubble_sim: error: " << e.what() << "\n";
    return 1;
  }
}
