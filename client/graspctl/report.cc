#include "report.h"

#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "grasp_web_assets.h"
#include "json_string.h"

namespace graspctl {
namespace {

std::string Number(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

std::string HtmlEscape(const std::string& s) {
  std::string out;
  for (const char c : s) {
    switch (c) {
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '&':
        out += "&amp;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

int ContactCount(const Trace& t) {
  if (t.result.forces_size() > 0) return t.result.forces_size();
  return t.request.grasp().contacts_size();
}

// [[index...], [contact 0...], ...] for one phase and one quantity.
std::string Series(const Trace& t, grasp::v1::Phase phase, bool margin) {
  const int k = ContactCount(t);
  std::vector<std::string> rows(k + 1);
  bool first = true;
  for (const grasp::v1::Iteration& it : t.iterations) {
    if (it.phase() != phase || it.forces_size() != k) continue;
    const std::string sep = first ? "" : ",";
    rows[0] += sep + std::to_string(it.index());
    for (int i = 0; i < k; ++i) {
      const grasp::v1::ContactForce& f = it.forces(i);
      rows[i + 1] += sep + Number(margin ? f.margin() : f.normal());
    }
    first = false;
  }
  std::string out = "[";
  for (int i = 0; i <= k; ++i) out += (i ? ",[" : "[") + rows[i] + "]";
  return out + "]";
}

std::string Subtitle(const Trace& t) {
  const auto& w = t.request.wrench();
  std::ostringstream s;
  s << ContactCount(t) << " contacts; f_e = [" << w.force().x() << ", " << w.force().y() << ", "
    << w.force().z() << ", " << w.torque().x() << ", " << w.torque().y() << ", " << w.torque().z()
    << "]; method "
    << grasp::v1::Method_Name(t.request.options().method() == grasp::v1::METHOD_UNSPECIFIED
                                  ? grasp::v1::NEWTON
                                  : t.request.options().method())
    << "; rho_d = " << t.request.options().initial_margin();
  if (t.request.options().has_margin_floor()) {
    s << "; margin floor " << t.request.options().margin_floor();
  }
  s << "; status " << grasp::v1::SolveStatus_Name(t.result.status());
  return s.str();
}

std::string ForcesTable(const google::protobuf::RepeatedPtrField<grasp::v1::ContactForce>& f) {
  std::ostringstream s;
  s << "<table><thead><tr><th>contact</th><th>f1 (t)</th><th>f2 (&tau;)</th><th>f3 (n)</th>"
       "<th>f4 (torsion)</th><th>margin &rho;</th></tr></thead><tbody>";
  char buf[64];
  for (int i = 0; i < f.size(); ++i) {
    s << "<tr><td>" << i << "</td>";
    for (const double v :
         {f[i].tangent(), f[i].bitangent(), f[i].normal(), f[i].torsion(), f[i].margin()}) {
      std::snprintf(buf, sizeof buf, "%.4f", v);
      s << "<td>" << buf << "</td>";
    }
    s << "</tr>";
  }
  s << "</tbody></table>";
  return s.str();
}

constexpr char kPage[] = R"page(<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<title>graspd: @TITLE@</title>
<style>@CSS@</style>
<style>
body { font-family: sans-serif; margin: 24px; color: #222; }
h1 { font-size: 20px; margin-bottom: 4px; } .sub { color: #555; margin-bottom: 16px; }
.chart { margin: 12px 0 28px; } table { border-collapse: collapse; margin: 8px 0 24px; }
th, td { border: 1px solid #ccc; padding: 3px 10px; text-align: right; font-variant-numeric: tabular-nums; }
th { background: #f3f3f3; } .empty { color: #888; font-style: italic; }
</style></head>
<body>
<h1>@TITLE@</h1>
<div class="sub">@SUBTITLE@</div>
<h2>Safe initial values: normal forces per iteration</h2><div class="chart" id="initial"></div>
<h2>Optimisation: normal forces per iteration</h2><div class="chart" id="forces"></div>
<h2>Optimisation: safety margins per iteration</h2><div class="chart" id="margins"></div>
<h2>Final forces</h2>@FINAL@
<h2>Safe initial values</h2>@INITIAL@
<script>@JS@</script>
<script>
const trace = @DATA@;
const colors = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2"];
function fingers(n) {
  const s = [{ label: "iteration" }];
  for (let i = 0; i < n; i++) s.push({ label: "contact " + i, stroke: colors[i % colors.length], width: 2 });
  return s;
}
function draw(id, data, ylabel, extra, yrange) {
  const el = document.getElementById(id);
  if (data[0].length === 0) { el.innerHTML = '<p class="empty">no iterations in this phase</p>'; return 0; }
  const series = fingers(data.length - 1);
  const all = data.slice();
  for (const line of extra || []) {
    series.push({ label: line.label, stroke: "#555", dash: [6, 4], width: 1 });
    all.push(data[0].map(() => line.value));
  }
  new uPlot({ width: Math.min(1100, window.innerWidth - 60), height: 320, series: series,
              scales: yrange ? { x: { time: false }, y: { range: yrange } } : { x: { time: false } },
              axes: [{ label: "iteration" }, { label: ylabel }] }, all, el);
  return 1;
}
let drawn = 0;
drawn += draw("initial", trace.initial, "normal force f3");
drawn += draw("forces", trace.forces, "normal force f3");
const lines = [{ label: "rho = 0", value: 0 }];
if (trace.floor !== null) lines.push({ label: "margin floor", value: trace.floor });
// Margins lie in [0, 1] inside the cones; far outside they run to -infinity,
// so the axis shows [-1, 1] (the paper's Fig. 2(c) range and below zero).
drawn += draw("margins", trace.margins, "safety margin rho (axis clipped to [-1, 1])", lines, [-1, 1]);
document.body.dataset.plotsDrawn = String(drawn);
</script>
</body></html>
)page";

void Replace(std::string* s, const std::string& key, const std::string& value) {
  for (size_t pos = s->find(key); pos != std::string::npos;
       pos = s->find(key, pos + value.size())) {
    s->replace(pos, key.size(), value);
  }
}

bool WriteFile(const std::string& path, const std::string& text, std::string* error) {
  std::ofstream out(path, std::ios::binary);
  out << text;
  if (!out) {
    *error = "cannot write '" + path + "'";
    return false;
  }
  return true;
}

}  // namespace

bool WriteHtmlReport(const Trace& t, const std::string& path, std::string* error) {
  const std::string title =
      t.request.grasp().id().empty() ? "grasp force optimisation" : t.request.grasp().id();
  std::ostringstream data;
  data << "{\"initial\":" << Series(t, grasp::v1::INITIAL, false)
       << ",\"forces\":" << Series(t, grasp::v1::OPTIMIZE, false)
       << ",\"margins\":" << Series(t, grasp::v1::OPTIMIZE, true) << ",\"floor\":"
       << (t.request.options().has_margin_floor() ? Number(t.request.options().margin_floor())
                                                  : "null")
       << ",\"title\":" << JsonString(title) << "}";
  // Order matters: the library text is inserted last so that no key inside
  // it is ever replaced.
  std::string page = kPage;
  Replace(&page, "@TITLE@", HtmlEscape(title));
  Replace(&page, "@SUBTITLE@", HtmlEscape(Subtitle(t)));
  Replace(&page, "@FINAL@", ForcesTable(t.result.forces()));
  Replace(&page, "@INITIAL@", ForcesTable(t.result.initial().forces()));
  Replace(&page, "@DATA@", data.str());
  Replace(&page, "@CSS@", grasp::web::kUplotCss);
  const size_t js = page.find("@JS@");
  page.replace(js, 4, grasp::web::kUplotJs);
  return WriteFile(path, page, error);
}

bool WriteSvgReport(const Trace& t, const std::string& path, std::string* error) {
  if (std::system("command -v gnuplot > /dev/null 2>&1") != 0) {
    *error = "--svg needs gnuplot on PATH (Debian package gnuplot-nox)";
    return false;
  }
  char tmpl[] = "/tmp/graspctl-svg-XXXXXX";
  if (mkdtemp(tmpl) == nullptr) {
    *error = "cannot create a temporary folder";
    return false;
  }
  const std::string dir = tmpl;
  const int k = ContactCount(t);
  // One data file per phase: index, then f3 and rho per finger.
  for (const auto& [phase, name] :
       {std::pair{grasp::v1::INITIAL, "initial"}, std::pair{grasp::v1::OPTIMIZE, "optimize"}}) {
    std::ofstream out(dir + "/" + name + ".dat");
    for (const grasp::v1::Iteration& it : t.iterations) {
      if (it.phase() != phase || it.forces_size() != k) continue;
      out << it.index();
      for (int i = 0; i < k; ++i) out << ' ' << Number(it.forces(i).normal());
      for (int i = 0; i < k; ++i) out << ' ' << Number(it.forces(i).margin());
      // Reference lines as columns: rho = 0 and the margin floor.
      out << " 0 " << Number(t.request.options().margin_floor()) << '\n';
    }
  }
  std::string title =
      t.request.grasp().id().empty() ? "grasp force optimisation" : t.request.grasp().id();
  for (char& c : title) {
    if (c == '"' || c == '\\') c = '_';
  }
  std::ostringstream g;
  g << "set terminal svg size 960,1200 dynamic font 'sans,11'\n"
    << "set output '" << path << "'\n"
    << "set multiplot layout 3,1 title \"" << title << "\"\n"
    << "set key outside right\nset grid\nset xlabel 'iteration'\n"
    << "k = " << k << "\n"
    << "set title 'Safe initial values: normal forces'\nset ylabel 'f3'\n"
    << "plot for [i=1:k] '" << dir
    << "/initial.dat' using 1:(column(i+1)) with lines lw 2 "
       "title sprintf('contact %d', i - 1)\n"
    << "set title 'Optimisation: normal forces'\n"
    << "plot for [i=1:k] '" << dir
    << "/optimize.dat' using 1:(column(i+1)) with lines lw 2 "
       "title sprintf('contact %d', i - 1)\n"
    << "set title 'Optimisation: safety margins (axis clipped to [-1, 1])'\n"
    << "set ylabel 'rho'\nset yrange [-1:1]\n";
  const std::string data = "'" + dir + "/optimize.dat'";
  g << "plot for [i=1:k] " << data
    << " using 1:(column(k+i+1)) with lines lw 2 title sprintf('contact %d', i - 1), " << data
    << " using 1:(column(2*k+2)) with lines dt 2 lc 'black' title 'rho = 0'";
  if (t.request.options().has_margin_floor()) {
    g << ", " << data
      << " using 1:(column(2*k+3)) with lines dt 3 lw 2 lc rgb '#b03030' title 'margin floor'";
  }
  g << "\nunset multiplot\n";
  const std::string script = dir + "/plot.gp";
  if (!WriteFile(script, g.str(), error)) return false;
  const std::string cmd = "gnuplot '" + script + "' 2> '" + dir + "/gnuplot.err'";
  const int rc = std::system(cmd.c_str());
  std::ifstream err(dir + "/gnuplot.err");
  std::stringstream err_text;
  err_text << err.rdbuf();
  for (const char* f : {"initial.dat", "optimize.dat", "plot.gp", "gnuplot.err"}) {
    std::remove((dir + "/" + f).c_str());
  }
  rmdir(dir.c_str());
  if (rc != 0) {
    *error = "gnuplot failed: " + err_text.str();
    return false;
  }
  return true;
}

}  // namespace graspctl
