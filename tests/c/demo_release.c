/* Loads the embedded demo (body and dynamics), steps a character, frees every handle and
 * exits: run under valgrind by .ci/check-library, which requires zero bytes still reachable
 * (the library releases its demo cache with the last model that uses it). */
#include <stdio.h>
#include "dsnet.h"

int main(void) {
    const char *names[2] = {NULL, "demo"};
    for (int round = 0; round < 2; round++) {
        dsnet_model *model = NULL;
        dsnet_character *ch = NULL;
        if (dsnet_model_load_demo(names[round], NULL, &model) != DSNET_STATUS_OK ||
            dsnet_character_new(model, NULL, 0, &ch) != DSNET_STATUS_OK) {
            fprintf(stderr, "demo_release: %s\n", dsnet_last_error());
            return 1;
        }
        float pose[72] = {0}, transl[3] = {0.0f, 0.9f, 0.0f};
        for (int t = 0; t < 3; t++) {
            pose[5] = 0.1f * (float)t;
            if (dsnet_character_step(ch, pose, 72, transl, NULL, 0) != DSNET_STATUS_OK) {
                fprintf(stderr, "demo_release: %s\n", dsnet_last_error());
                return 1;
            }
        }
        dsnet_character_free(ch);
        dsnet_model_free(model);
    }
    puts("demo_release: loaded, stepped and freed the demo twice");
    return 0;
}
