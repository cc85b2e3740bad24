// `cosafe run FILE.yaml`: one experiment with every service in one process
// over the inproc transport (services/embedded), results in SQLite.
//
// Order of work, so that a bad file never touches the database: the YAML is
// loaded (unknown key, wrong type: an error naming file:line:col and the key
// path), --variant and --set overrides applied, the spec validated
// (cross-field and range checks) and converted to the libraries' options;
// only then is the database opened (created with its directory when absent)
// and the run started. While it runs, a progress bar shows the phase, steps,
// steps/s, mean training return, safety rate and ETA; at the end a results
// table, the run id and the report path are printed. For a co-safe run (tag
// recipe=co_safe or the metric cosafe/co_safe/total_dtw_mean) the table has
// rows baseline / co-safe (total DTW and ToC, mean +- std over the trials,
// success rate, collisions, minimum separation) and a line with the total
// DTW and ToC changes beside the thesis's (2 and 4 agents, §2.5.2).
#pragma once

#include <string>
#include <vector>

namespace cosafe::cli {

struct RunCommandArgs {
  std::string experiment_file;              // required: the experiment YAML
  std::string db_path = "runs/cosafe.db";   // SQLite metrics database; default runs/cosafe.db
  std::vector<std::string> overrides;       // --set key=value, applied in order after the variant
  std::string variant;                      // --variant NAME from the file's variants; default none
  bool quiet = false;                       // no progress bar (results are still printed)
  bool report = true;                       // write the HTML report at the end; default true
  std::string report_dir;                   // default: output.report_dir or runs/<run_id>/report
};

// Runs the experiment. Exit code: 0 success, 2 bad experiment file or
// arguments (nothing written), 1 the run failed (the run is marked FAILED
// in the database with the reason).
int RunCommand(const RunCommandArgs& args);

}  // namespace cosafe::cli
