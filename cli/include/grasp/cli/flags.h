// The command-line layer graspd and graspctl share, on CLI11: one parser
// for both, help text generated from the options themselves (each flag's
// default is read from the variable it is bound to, so a default lives
// only where the variable is declared), checks whose messages name the
// flag, and an environment fallback with precedence flag > environment >
// default whose errors name the variable.
#pragma once

#include <CLI/CLI.hpp>
#include <charconv>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <sstream>
#include <string>
#include <system_error>
#include <type_traits>
#include <utility>
#include <vector>

namespace grasp::cli {

// A number in [lo, hi], as a CLI11 transform: "--workers: needs a whole
// number in [0, 256], not '300'". Whole numbers are read in base 10 only
// (CLI11's own conversion would read "010" as octal) and handed on in
// canonical form. `want` replaces the generated description of the range.
template <typename T>
CLI::Validator Number(T lo, T hi, std::string want = "") {
  static_assert(std::is_arithmetic_v<T>);
  if (want.empty()) {
    std::ostringstream w;
    w << (std::is_integral_v<T> ? "a whole number" : "a number");
    if (hi == std::numeric_limits<T>::max()) {
      w << " >= " << lo;
    } else {
      w << " in [" << lo << ", " << hi << "]";
    }
    want = w.str();
  }
  return CLI::Validator(
      [lo, hi, want](std::string& s) -> std::string {
        T v{};
        bool ok = false;
        if constexpr (std::is_integral_v<T>) {
          const char* end = s.data() + s.size();
          const auto r = std::from_chars(s.data(), end, v);
          ok = r.ec == std::errc() && r.ptr == end;
        } else {
          char* end = nullptr;
          v = static_cast<T>(std::strtod(s.c_str(), &end));
          ok = !s.empty() && end == s.c_str() + s.size();
        }
        if (!ok || !(v >= lo && v <= hi)) {
          return "needs " + want + ", not '" + s + "'";
        }
        if constexpr (std::is_integral_v<T>) s = std::to_string(v);
        return std::string();
      },
      want, "number");
}

// One of the given words: "--rpc: needs one of solve, stream, check, not
// 'fly'".
inline CLI::Validator OneOf(std::vector<std::string> words) {
  std::string list;
  for (const std::string& w : words) list += (list.empty() ? "" : ", ") + w;
  return CLI::Validator(
      [words, list](std::string& s) -> std::string {
        for (const std::string& w : words) {
          if (s == w) return std::string();
        }
        return "needs one of " + list + ", not '" + s + "'";
      },
      list, "one of");
}

// A value that is not empty.
inline CLI::Validator NonEmpty() {
  return CLI::Validator(
      [](std::string& s) -> std::string { return s.empty() ? "needs a value" : std::string(); }, "",
      "non-empty");
}

// Help in graspd's and graspctl's form, generated from the parser:
//
//   usage: graspctl solve [flags]
//
//     solve   the command's description
//   flags:
//     --request FILE   what it is (default X) [ENVIRONMENT_VARIABLE]
//
// and the footer. Also keeps each option's environment variable, for the
// help and for ApplyEnvironment.
class Formatter : public CLI::Formatter {
 public:
  static constexpr int kColumn = 32;  // where descriptions start
  static constexpr int kWidth = 80;   // lines are wrapped to this

  Formatter() { column_width(kColumn); }

  // Names the environment variable read for `option` when the command line
  // does not give it. Returns the option.
  CLI::Option* Env(CLI::Option* option, std::string variable) {
    env_.emplace_back(option, std::move(variable));
    return option;
  }
  const std::vector<std::pair<CLI::Option*, std::string>>& env() const { return env_; }

  std::string make_help(const CLI::App* app, std::string name,
                        CLI::AppFormatMode mode) const override {
    if (mode == CLI::AppFormatMode::Sub) return make_expanded(app);
    std::ostringstream out;
    const bool commands = !app->get_subcommands({}).empty();
    out << "usage: " << name << (commands ? " COMMAND" : "") << " [flags]\n\n";
    if (app->get_parent() != nullptr) {
      out << make_subcommand(app);  // a command: its line of the list
    } else if (!app->get_description().empty()) {
      out << app->get_description() << "\n";
    }
    out << make_groups(app, mode);
    out << make_subcommands(app, mode);
    out << "\n" << make_footer(app);
    std::string text = out.str();
    for (size_t at; (at = text.find("\n\n\n")) != std::string::npos;) {
      text.erase(at, 1);
    }
    return text;
  }

  // A command's line in a list of commands: its name and its description.
  std::string make_subcommand(const CLI::App* sub) const override {
    std::ostringstream out;
    CLI::detail::format_help(out, sub->get_display_name(true),
                             Wrap(sub->get_description(), kWidth - kColumn), kColumn);
    return out.str();
  }

  // " VALUE" (or the option's own text, e.g. " FILE"); nothing for flags.
  std::string make_option_opts(const CLI::Option* opt) const override {
    if (IsFlag(opt)) return std::string();
    const std::string text = opt->get_option_text();
    return " " + (text.empty() ? std::string("VALUE") : text);
  }

  // The description, the default (the bound variable's value when the
  // option was made) and the environment variable.
  std::string make_option_desc(const CLI::Option* opt) const override {
    std::string desc = opt->get_description();
    if (!IsFlag(opt) && !opt->get_default_str().empty()) {
      desc += " (default " + opt->get_default_str() + ")";
    }
    for (const auto& [option, variable] : env_) {
      if (option == opt) desc += " [" + variable + "]";
    }
    return Wrap(desc, kWidth - kColumn);
  }

  // A flag takes no value (--live-view; --live-view=false is accepted too).
  static bool IsFlag(const CLI::Option* opt) { return opt->get_expected_max() == 0; }

  // Words into lines of at most `width` characters (a longer word alone).
  static std::string Wrap(const std::string& text, size_t width) {
    std::string out, line;
    std::istringstream words(text);
    for (std::string word; words >> word;) {
      if (!line.empty() && line.size() + 1 + word.size() > width) {
        out += line + "\n";
        line.clear();
      }
      line += (line.empty() ? "" : " ") + word;
    }
    return out + line;
  }

 private:
  std::vector<std::pair<CLI::Option*, std::string>> env_;
};

// For every option with an environment variable (Formatter::Env) that the
// command line did not give: the variable's value, checked and converted as
// the flag's would be (a flag's empty value is "true"). Call after a
// successful parse. False, with an error naming the variable, on a bad
// value: "GRASPD_WORKERS='x': needs a whole number in [0, 256], not 'x'
// (--workers)". A flag's variable takes true/false, yes/no, on/off, 1/0.
inline bool ApplyEnvironment(const Formatter& formatter, std::string* error) {
  for (const auto& [option, variable] : formatter.env()) {
    if (option->count() > 0) continue;  // the flag wins
    const char* set = std::getenv(variable.c_str());
    if (set == nullptr) continue;
    std::string value = set;
    const bool flag = Formatter::IsFlag(option);
    if (flag && value.empty()) value = "true";
    try {
      option->add_result(value);
      option->run_callback();
    } catch (const CLI::ParseError& e) {
      std::string why = e.what();
      const std::string prefix = option->get_name() + ": ";
      if (why.rfind(prefix, 0) == 0) why = why.substr(prefix.size());
      if (flag) why = "needs true or false, not '" + value + "'";
      *error = variable + "='" + value + "': " + why + " (" + option->get_name() + ")";
      return false;
    }
  }
  return true;
}

// A parse error in the project's words. CLI11 says "The following
// arguments were not expected: x --bogus" for anything a command does not
// take, last first ("1 --warmup" for "--warmup 1"); this names them in the
// command line's order (from the app's remaining arguments, each quoted
// when it has a space), the command, and where its flags are listed.
inline std::string ParseErrorMessage(const CLI::ParseError& e, const CLI::App& app,
                                     const std::string& command) {
  std::string why = e.what();
  if (dynamic_cast<const CLI::ExtrasError*>(&e) != nullptr) {
    std::string extras;
    for (const std::string& arg : app.remaining(/*recurse=*/true)) {
      if (!extras.empty()) extras += " ";
      extras += arg.find(' ') == std::string::npos ? arg : "'" + arg + "'";
    }
    if (extras.empty()) {  // (not expected: CLI11 keeps them) its own list
      const std::size_t colon = why.find(": ");
      extras = colon == std::string::npos ? why : why.substr(colon + 2);
    }
    return "'" + command + "' does not take " + extras + " (" + command +
           " --help lists what it takes)";
  }
  return why;
}

}  // namespace grasp::cli
